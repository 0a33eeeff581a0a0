"""MapStore: the base map, the static-obstacle patches applied to it, and the version.

Durability: `apply` and `reset` return only after their journal record is fsync'd. Every
`snapshot_every` records the whole grid is written as an atomic snapshot and the journal is
restarted after it. Opening rebuilds base map + snapshot + journal (see `journal` for what damage
is tolerated). One process owns a state directory at a time (an flock on `lock`); within it,
calls are serialised by a mutex, so concurrent clients all survive.

Frames: patch coordinates are metres in the map frame (the frame of the base map's origin).

Errors: `PatchError(code, message)` for a refused patch (nothing changes, nothing is journaled);
`StoreError` for a state directory that cannot be opened (corrupt, foreign, in use).
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import threading
import time
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.gridmap import OCCUPIED, GridMap

from .journal import (
    Journal,
    JournalCorrupt,
    read_records,
    read_snapshot,
    write_snapshot,
)
from .mapfolder import DEFAULT_ROBOT_RADIUS_M, MapFolderError, load_map_folder

JOURNAL = "journal.log"
SNAPSHOT = "snapshot.bin"
LOCK = "lock"


class StoreError(RuntimeError):
    """The store's state directory cannot be opened or written."""


BOX_AREA_FACTOR = 25  # a polygon's bounding box may be this many times max_patch_area_m2
MAX_NAME = 128  # robot name, characters
MAX_REASON = 2000  # characters


class PatchError(ValueError):
    """A refused patch. `code` is one of BAD_FIELD, EMPTY, NAN, OUT_OF_MAP, TOO_LARGE,
    DEGENERATE, SELF_INTERSECTING."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


@dataclass
class StoreConfig:
    robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M
    snapshot_every: int = 64  # journal records between snapshots
    max_patch_area_m2: float = 4.0  # a static obstacle bigger than this is a mistake
    max_patch_points: int = 200_000
    max_polygon_vertices: int = 1000  # an obstacle outline; the crossing check is O(n^2)


def grid_digest(grid: GridMap) -> str:
    h = hashlib.sha256()
    h.update(np.asarray(grid.occ.shape, np.int64).tobytes())
    h.update(np.array([grid.resolution_m, *grid.origin_xy_m], np.float64).tobytes())
    h.update(grid.occ.tobytes())
    return h.hexdigest()


def patch_cells(grid: GridMap, patch: Mapping[str, Any], cfg: StoreConfig) -> np.ndarray:
    """Flat cell indices (`iy * W + ix`, uint32, sorted) a patch marks; raises PatchError."""
    has_poly, has_pts = patch.get("polygon") is not None, patch.get("points") is not None
    if has_poly == has_pts:
        raise PatchError("BAD_FIELD", "a patch needs exactly one of 'polygon' or 'points'")
    field = "polygon" if has_poly else "points"
    try:
        xy = np.asarray(patch[field], dtype=np.float64)
    except (TypeError, ValueError):
        raise PatchError("BAD_FIELD", f"'{field}' must be a list of [x, y] numbers") from None
    if xy.size == 0:
        raise PatchError("EMPTY", f"'{field}' holds no points")
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise PatchError("BAD_FIELD", f"'{field}' must have shape [N, 2], got {list(xy.shape)}")
    if len(xy) > cfg.max_patch_points:
        raise PatchError("TOO_LARGE", f"{len(xy)} points > max_patch_points {cfg.max_patch_points}")
    if not np.isfinite(xy).all():
        raise PatchError("NAN", f"'{field}' holds NaN or infinite coordinates")
    if has_poly and len(xy) < 3:
        raise PatchError("EMPTY", f"a polygon needs at least 3 vertices, got {len(xy)}")
    if has_poly:
        xy = _check_polygon(xy, cfg)
    h, w = grid.shape
    res, (ox, oy) = grid.resolution_m, grid.origin_xy_m
    fx, fy = (xy[:, 0] - ox) / res, (xy[:, 1] - oy) / res
    outside = (fx < 0) | (fy < 0) | (fx >= w) | (fy >= h)
    if outside.any():
        i = int(np.argmax(outside))
        raise PatchError(
            "OUT_OF_MAP",
            f"{field}[{i}] = ({xy[i, 0]:.3f}, {xy[i, 1]:.3f}) m is outside the map "
            f"[{ox:.2f}, {ox + w * res:.2f}] x [{oy:.2f}, {oy + h * res:.2f}] m",
        )
    if has_poly:
        area = 0.5 * abs(
            float(np.dot(xy[:, 0], np.roll(xy[:, 1], -1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], -1)))
        )
        if area > cfg.max_patch_area_m2:
            raise PatchError(
                "TOO_LARGE",
                f"polygon area {area:.2f} m^2 > max_patch_area_m2 {cfg.max_patch_area_m2}",
            )
        box_m2 = float(np.ptp(xy[:, 0]) * np.ptp(xy[:, 1]))
        if box_m2 > BOX_AREA_FACTOR * cfg.max_patch_area_m2:  # bounds the rasterising work
            raise PatchError(
                "TOO_LARGE",
                f"polygon spans {box_m2:.1f} m^2 (bounding box) > {BOX_AREA_FACTOR} x "
                f"max_patch_area_m2 {cfg.max_patch_area_m2}",
            )
        ix, iy = _polygon_cells(fx, fy)
    else:
        ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    cells = np.unique(iy * w + ix).astype(np.uint32)
    area = len(cells) * res * res
    if area > cfg.max_patch_area_m2:
        raise PatchError(
            "TOO_LARGE", f"patch covers {area:.2f} m^2 > max_patch_area_m2 {cfg.max_patch_area_m2}"
        )
    return cells


def _check_polygon(xy: np.ndarray, cfg: StoreConfig) -> np.ndarray:
    """Vertices without repeats (consecutive or closing); refuses degenerate and
    self-intersecting outlines, whose inside is not defined."""
    if len(xy) > cfg.max_polygon_vertices:
        raise PatchError(
            "TOO_LARGE", f"{len(xy)} vertices > max_polygon_vertices {cfg.max_polygon_vertices}"
        )
    keep = np.any(xy != np.roll(xy, 1, axis=0), axis=1)
    xy = xy[keep] if keep.any() else xy[:1]
    if len(xy) < 3:
        raise PatchError("DEGENERATE", f"the polygon has {len(xy)} distinct vertices; it needs 3")
    pair = _crossing_edges(xy)
    if pair is not None:
        raise PatchError(
            "SELF_INTERSECTING",
            f"edges {pair[0]} and {pair[1]} of the polygon cross or touch; send a simple outline",
        )
    area2 = float(np.dot(xy[:, 0], np.roll(xy[:, 1], -1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], -1)))
    if abs(area2) <= 1e-12 * max(1.0, float(np.abs(xy).max()) ** 2):
        raise PatchError("DEGENERATE", "the polygon has zero area (its vertices are collinear)")
    return xy


def _crossing_edges(xy: np.ndarray) -> tuple[int, int] | None:
    """The first pair of non-adjacent edges that cross or touch, or None."""
    n = len(xy)
    a, b = xy, np.roll(xy, -1, axis=0)  # edge k runs a[k] -> b[k]
    i, j = np.triu_indices(n, k=2)
    ok = ~((i == 0) & (j == n - 1))  # the first and last edges share a vertex
    i, j = i[ok], j[ok]

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return np.sign(
            (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])
        )

    o1, o2 = orient(a[i], b[i], a[j]), orient(a[i], b[i], b[j])
    o3, o4 = orient(a[j], b[j], a[i]), orient(a[j], b[j], b[i])
    lo_i, hi_i = np.minimum(a[i], b[i]), np.maximum(a[i], b[i])
    lo_j, hi_j = np.minimum(a[j], b[j]), np.maximum(a[j], b[j])
    boxes = np.all((lo_i <= hi_j) & (lo_j <= hi_i), axis=1)  # collinear edges must overlap
    hit = (o1 * o2 <= 0) & (o3 * o4 <= 0) & boxes
    if not hit.any():
        return None
    k = int(np.argmax(hit))
    return int(i[k]), int(j[k])


def _polygon_cells(fx: np.ndarray, fy: np.ndarray, sub: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Cells (ix, iy) a polygon overlaps; vertices in cell units (fx, fy).

    Tested on a window `sub` times finer than the map: a cell is marked when the polygon covers
    one of its sub-cell centres (`sub` is odd, so the cell's own centre is one of them: a cell
    whose centre is inside is always marked); each vertex, nudged inwards, marks its own cell
    so that a polygon thinner than a sub-cell still marks something.
    """
    x0, y0 = int(np.floor(fx.min())), int(np.floor(fy.min()))
    x1, y1 = int(np.floor(fx.max())) + 1, int(np.floor(fy.max())) + 1
    # sub-cell centres of the window, tested with the even-odd crossing rule
    gx = x0 + (np.arange((x1 - x0) * sub) + 0.5) / sub
    gy = y0 + (np.arange((y1 - y0) * sub) + 0.5) / sub
    px, py = np.meshgrid(gx, gy)
    inside = np.zeros(px.shape, bool)
    ax, ay, bx, by = fx, fy, np.roll(fx, -1), np.roll(fy, -1)
    for i in range(len(fx)):
        if ay[i] == by[i]:
            continue
        crosses = (ay[i] > py) != (by[i] > py)
        xc = ax[i] + (py - ay[i]) * (bx[i] - ax[i]) / (by[i] - ay[i])
        inside ^= crosses & (px < xc)
    sy, sx = np.nonzero(inside)
    cx, cy = fx.mean(), fy.mean()
    vx = np.floor(fx + 1e-6 * np.sign(cx - fx)).astype(np.int64)
    vy = np.floor(fy + 1e-6 * np.sign(cy - fy)).astype(np.int64)
    return (np.concatenate([sx // sub + x0, vx]), np.concatenate([sy // sub + y0, vy]))


def _who(robot: Any, reason: Any) -> tuple[str, str]:
    """(robot, reason) of a request, checked: a non-empty name and a bounded reason."""
    if not isinstance(robot, str) or not robot.strip():
        raise PatchError("BAD_FIELD", "'robot' must name who sends the request")
    if len(robot) > MAX_NAME:
        raise PatchError("BAD_FIELD", f"'robot' is {len(robot)} characters; at most {MAX_NAME}")
    if not isinstance(reason, str):
        raise PatchError("BAD_FIELD", "'reason' must be a string")
    if len(reason) > MAX_REASON:
        raise PatchError("BAD_FIELD", f"'reason' is {len(reason)} characters; at most {MAX_REASON}")
    return robot, reason


class MapStore:
    """Base map + patches + version, durable in `state_dir`. Use `MapStore.open`."""

    def __init__(self, base: GridMap, state_dir: Path, cfg: StoreConfig, lock_fd: int) -> None:
        self.cfg = cfg
        self.state_dir = state_dir
        self._base = base
        self._digest = grid_digest(base)
        self._occ = base.occ.copy()
        self._version = 0
        self._since_snapshot = 0
        self._patches = 0
        self._mutex = threading.Lock()
        self._lock_fd = lock_fd
        self._journal: Journal | None = None
        self.recovered_torn: Path | None = None  # where a torn tail was kept, if any

    @classmethod
    def open(
        cls,
        base_map: str | os.PathLike[str] | GridMap,
        state_dir: str | os.PathLike[str],
        cfg: StoreConfig | None = None,
    ) -> MapStore:
        """Load the base map (folder of ours or any map_server YAML, or a GridMap) and rebuild
        the patched map from `state_dir` (created if missing)."""
        cfg = cfg or StoreConfig()
        if isinstance(base_map, GridMap):
            base = GridMap(base_map.occ.copy(), base_map.resolution_m, base_map.origin_xy_m)
        else:
            try:
                base = load_map_folder(base_map, cfg.robot_radius_m).grid
            except MapFolderError as e:
                raise StoreError(f"base map refused: {e}") from None
        sdir = Path(state_dir)
        sdir.mkdir(parents=True, exist_ok=True)
        fd = os.open(sdir / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreError(f"{sdir}: the store is open in another process") from None
        store = cls(base, sdir, cfg, fd)
        try:
            store._recover()
        except BaseException:
            store.close()
            raise
        return store

    # --- recovery ---------------------------------------------------------------------------

    def _recover(self) -> None:
        jpath, spath = self.state_dir / JOURNAL, self.state_dir / SNAPSHOT
        snap_version = 0
        if spath.exists():
            try:
                snap = read_snapshot(spath)
            except JournalCorrupt as e:
                raise StoreError(str(e)) from None
            self._check_base(snap.get("base"), spath)
            try:
                # at most one byte more than the grid: a larger snapshot is refused unread
                raw = zlib.decompressobj().decompress(snap["occ"], self._occ.size + 1)
                occ = np.frombuffer(raw, np.int8)
                snap_version = self._version = int(snap["version"])
                self._patches = int(snap.get("patches", 0))
            except (KeyError, TypeError, ValueError, zlib.error) as e:
                raise StoreError(f"{spath}: malformed snapshot: {e!r}") from None
            if occ.size != self._occ.size:
                raise StoreError(f"{spath}: snapshot grid size does not match the base map")
            self._occ = occ.reshape(self._occ.shape).copy()
        if not jpath.exists():
            if spath.exists():  # the journal is replaced atomically, never removed
                raise StoreError(
                    f"{jpath}: missing beside {spath.name}; patches after the "
                    "snapshot would be lost, refusing to open"
                )
            Journal.create(jpath, self._header())
        else:
            try:
                records, good, size = read_records(jpath)
            except JournalCorrupt as e:
                raise StoreError(f"{e}; refusing to open (nothing was modified)") from None
            if not records:
                if spath.exists():
                    raise StoreError(f"{jpath}: no header record beside {spath.name}")
                # a brand-new store killed while creating its journal: keep any bytes aside
                Journal.truncate_torn(jpath, 0, size)
                Journal.create(jpath, self._header())
            else:
                head = records[0]
                if head.get("op") != "header":
                    raise StoreError(f"{jpath}: first record is not a header")
                self._check_base(head.get("base"), jpath)
                after = int(head.get("after_version", 0))
                if after > snap_version:
                    raise StoreError(
                        f"{jpath}: journal starts after version {after} but the snapshot holds "
                        f"version {snap_version} (snapshot missing or stale)"
                    )
                try:
                    self._replay(records[1:], snap_version, jpath)
                except (KeyError, TypeError, ValueError) as e:  # StoreError passes through
                    raise StoreError(f"{jpath}: malformed record: {e!r}") from None
                self.recovered_torn = Journal.truncate_torn(jpath, good, size)
        self._journal = Journal(jpath)

    def _check_base(self, digest: Any, where: Path) -> None:
        if digest != self._digest:
            raise StoreError(
                f"{where}: belongs to a different base map (digest mismatch); "
                "move the state directory away to start afresh"
            )

    def _header(self) -> dict[str, Any]:
        return {
            "op": "header",
            "base": self._digest,
            "after_version": self._version,
            "created_ns": time.time_ns(),
        }

    def _replay(self, records: list[dict[str, Any]], snap_version: int, where: Path) -> None:
        for rec in records:
            v = int(rec.get("version", -1))
            if v <= snap_version:
                continue  # already in the snapshot
            if v != self._version + 1:
                raise StoreError(f"{where}: version {v} follows {self._version} (records lost)")
            op = rec.get("op")
            if op == "patch":
                cells = np.frombuffer(rec["cells"], np.uint32)
                if cells.size and int(cells.max()) >= self._occ.size:
                    raise StoreError(f"{where}: version {v} marks cells outside the map")
                self._occ.ravel()[cells] = OCCUPIED
                self._patches += 1
            elif op == "reset":
                self._occ = self._base.occ.copy()
                self._patches = 0
            else:
                raise StoreError(f"{where}: version {v} has unknown op {op!r}")
            self._version = v
            self._since_snapshot += 1

    # --- public API ---------------------------------------------------------------------------

    @property
    def version(self) -> int:
        return self._version

    @property
    def patch_count(self) -> int:
        """Patches applied since the base map or the last reset."""
        return self._patches

    def grid(self) -> GridMap:
        """A copy of the current map (base + patches), stamped with the version."""
        with self._mutex:
            return GridMap(
                self._occ.copy(), self._base.resolution_m, self._base.origin_xy_m, self._version
            )

    def base(self) -> GridMap:
        return GridMap(self._base.occ.copy(), self._base.resolution_m, self._base.origin_xy_m)

    def apply(self, patch: Mapping[str, Any]) -> int:
        """Mark a static obstacle occupied; returns the new version once it is durable.

        `patch`: {robot: str, reason: str, stamp_ns: int (optional), and polygon: [[x, y], ...]
        or points: [N, 2] array}, map frame, metres. Raises PatchError (nothing changes).
        """
        robot, reason = _who(patch.get("robot"), patch.get("reason", ""))
        stamp = patch.get("stamp_ns", time.time_ns())
        if not isinstance(stamp, int) or isinstance(stamp, bool) or not 0 <= stamp < 2**63:
            raise PatchError("BAD_FIELD", "'stamp_ns' must be an integer in [0, 2^63)")
        cells = patch_cells(self._base, patch, self.cfg)
        field = "polygon" if patch.get("polygon") is not None else "points"
        geom = np.asarray(patch[field], np.float64)
        with self._mutex:
            rec = {
                "op": "patch",
                "version": self._version + 1,
                "stamp_ns": stamp,
                "robot": robot,
                "reason": reason,
                "cells": cells.tobytes(),
                field: geom.tobytes(),
                "n": len(geom),
            }

            def change() -> None:
                self._occ.ravel()[cells] = OCCUPIED
                self._patches += 1

            return self._commit(rec, change)

    def reset(self, robot: str = "", reason: str = "reset") -> int:
        """Back to the base map, as a new version (journaled). It drops every patch, so it
        must name who asks; raises PatchError otherwise."""
        robot, reason = _who(robot, reason)
        with self._mutex:

            def change() -> None:
                self._occ = self._base.occ.copy()
                self._patches = 0

            return self._commit(
                {
                    "op": "reset",
                    "version": self._version + 1,
                    "stamp_ns": time.time_ns(),
                    "robot": robot,
                    "reason": reason,
                },
                change,
            )

    def snapshot(self) -> None:
        """Write the current grid as a snapshot now and restart the journal after it."""
        with self._mutex:
            self._snapshot_locked()

    def close(self) -> None:
        if self._journal is not None:
            self._journal.close()
            self._journal = None
        if self._lock_fd >= 0:
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = -1

    def __enter__(self) -> MapStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- internals ----------------------------------------------------------------------------

    def _commit(self, rec: dict[str, Any], change: Callable[[], None]) -> int:
        """Journal `rec` (durable), then apply `change` in memory; the caller holds the mutex."""
        if self._journal is None:
            raise StoreError(f"{self.state_dir}: store is closed")
        self._journal.append(rec)
        change()
        self._version = int(rec["version"])
        self._since_snapshot += 1
        if self._since_snapshot >= self.cfg.snapshot_every:
            # the record is already durable; the snapshot only shortens the next recovery
            self._snapshot_locked()
        return self._version

    def _snapshot_locked(self) -> None:
        snap = {
            "base": self._digest,
            "version": self._version,
            "patches": self._patches,
            "occ": zlib.compress(self._occ.tobytes(), 1),
            "stamp_ns": time.time_ns(),
        }
        write_snapshot(self.state_dir / SNAPSHOT, snap)
        # a crash between these two steps leaves records <= version in the journal: skipped
        if self._journal is not None:
            self._journal.close()
        Journal.create(self.state_dir / JOURNAL, self._header())
        self._journal = Journal(self.state_dir / JOURNAL)
        self._since_snapshot = 0
