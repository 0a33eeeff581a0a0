"""`make explore`: the robot maps a world it has no map of, in the simulator.

`run_explore(spec)` starts the explore profile of the process graph (the mapper instead of the
localiser and the map store, the explorer sending the navigator to frontiers) over its own
router, waits until the explorer says `done` (no reachable frontier left) or `failed`, takes
the mapper's last map, stops everything, and writes the map folder the map store loads
(`map.yaml`, `map.pgm`, `meta.json` with the world -> map transform and the run's figures).
The run is scored from the simulator's truth: time to explore (simulator stamps, first goal
to done), distance driven, the mapper's pose error, and the navigable IoU of the map against
the world's ground truth with the count of obstacle cells marked navigable.

Then the 3-D scan (`scan_3d`): the recording's depth frames integrated into a TSDF volume at
the mapper's poses (`services.mapper.tsdf_run`, `--poses pose`), the extracted cloud through
the map store's pipeline into a second map folder (floor, obstacles to the robot's height),
with the mapper's map as the ray-cast grid that carves what walked through the volume and
says where the floor is (`services.map_store.rays`), scored the same way; the volume's map
alone is scored beside it. Both folders relate to the world through their sidecars, so `make demo
MAP=DIR` runs a mission on either.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from common.bus import Bus, open_bus
from common.gridmap import FREE, OCCUPIED, GridMap, save_map_server
from common.mapclient import MapUnavailable, fetch_map
from common.messages import ExploreState, PoseEstimate, Truth
from common.paths import ROOT
from common.router import free_port
from common.scanlog import LogFormatError
from evaluation.demo.mission import Tee, start_ready
from evaluation.slam.metrics import ate_rms
from evaluation.synthetic.site_map import score_map
from services.launch.bringup import Stack
from services.launch.graph import load_profile
from services.launch.naming import fresh_recording
from services.sim import world as world_mod
from services.sim.frames import FrameError, Rigid2D


@dataclass
class ExploreSpec:
    world: str = "worlds/default.yaml"
    out_dir: Path = ROOT / "runs" / "explore"
    map_out: Path | None = None  # default: <out_dir>/map
    robot: str = "r1"
    site: str = "lab"
    seed: int = 0
    camera_width: int = 320
    # a guard on the simulator's clock (truth stamps), not on the wall clock
    max_sim_s: float = 1800.0
    ready_timeout_s: float = 300.0
    quiet: bool = False
    node_args: dict[str, list[str]] = field(default_factory=dict)  # extra arguments per node
    scan_3d: bool = True  # the TSDF map too, into <map folder>-3d


@dataclass
class ExploreResult:
    state: str  # the explorer's last state: done | failed | exploring (the guard ran out)
    reason: str
    explore_s: float  # simulator time from the first goal to the end
    distance_m: float  # driven, from the truth
    goals: int
    iou: float
    obstacle_cells_navigable: int
    ate_m: float  # the mapper's pose against the truth, map frame, no re-alignment
    ate_aligned_m: float  # after the best SE(2) alignment
    collisions: int  # the simulator's collision events (the robot touched something)
    map_dir: Path | None
    recording: Path
    log: Path
    ready_s: float = 0.0
    scan: dict[str, Any] = field(default_factory=dict)  # the 3-D scan's folder, scores, timings
    walked_into: int = 0  # events of a person walking into the robot (not in `collisions`)

    def summary(self) -> dict[str, Any]:
        out = asdict(self)
        return {k: str(v) if isinstance(v, Path) else v for k, v in out.items()}


class Watch:
    """Truth, the mapper's poses and the explorer's state, as they come."""

    def __init__(self, bus: Bus, robot: str, say: Any) -> None:
        self.truth: list[tuple[int, float, float, float]] = []
        self.poses: list[tuple[int, float, float, float]] = []
        self.state: ExploreState | None = None
        self.say = say
        self.lock = threading.Lock()
        bus.subscribe(f"kinbot/sim/{robot}/truth", "Truth", self._on_truth)
        bus.subscribe(f"kinbot/{robot}/pose", "PoseEstimate", self._on_pose)
        bus.subscribe(f"kinbot/{robot}/explore/state", "ExploreState", self._on_state)
        self.collisions = 0
        self.walked_into = 0
        bus.subscribe(f"kinbot/sim/{robot}/collision", "Collision", self._on_collision)

    def _on_collision(self, m: Any, _k: str) -> None:
        with self.lock:
            if m.get("by_actor", False):
                self.walked_into += 1
            else:
                self.collisions += 1

    def _on_truth(self, m: Truth, _k: str) -> None:
        with self.lock:
            self.truth.append((int(m["stamp_ns"]), m["x"], m["y"], m["theta"]))

    def _on_pose(self, m: PoseEstimate, _k: str) -> None:
        with self.lock:
            self.poses.append((int(m["stamp_ns"]), m["x"], m["y"], m["theta"]))

    def _on_state(self, m: ExploreState, _k: str) -> None:
        with self.lock:
            old = self.state
            self.state = m
        if old is None or (m["state"], m["goals"]) != (old["state"], old["goals"]):
            self.say(f"explorer: {m['state']} (goal {m['goals']}): {m['reason']}")


def distance_driven(truth: np.ndarray) -> float:
    """Path length (m) of truth rows (t, x, y, theta)."""
    if len(truth) < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(truth[:, 1]), np.diff(truth[:, 2]))))


def pose_errors(poses: np.ndarray, truth: np.ndarray, world_to_map: Rigid2D) -> tuple[float, float]:
    """(RMS position error in the map frame, RMS after SE(2) alignment), m, of the estimated
    poses (t ns, x, y, theta) against the truth interpolated at their stamps."""
    t = truth[:, 0]
    inside = (poses[:, 0] >= t[0]) & (poses[:, 0] <= t[-1])
    est = poses[inside]
    if len(est) < 3:
        return math.nan, math.nan
    tx = np.interp(est[:, 0], t, truth[:, 1])
    ty = np.interp(est[:, 0], t, truth[:, 2])
    ref = np.array([world_to_map.apply(x, y)[:2] for x, y in zip(tx, ty, strict=True)])
    raw = float(np.sqrt(np.mean(np.sum((est[:, 1:3] - ref) ** 2, axis=1))))
    return raw, ate_rms(est[:, 1:4], np.column_stack([ref, np.zeros(len(ref))]))


def picture(grid: GridMap, trajectory: np.ndarray) -> np.ndarray:
    """The map (north up: free white, occupied black, unknown grey) with the map-frame
    trajectory (rows of x, y) in red."""
    img = np.full((*grid.shape, 3), 128, np.uint8)
    img[grid.occ == FREE] = 255
    img[grid.occ == OCCUPIED] = 0
    cells = np.floor((trajectory[:, :2] - np.asarray(grid.origin_xy_m)) / grid.resolution_m)
    cv2.polylines(img, [cells.astype(np.int32).reshape(-1, 1, 2)], False, (0, 0, 255), 1)
    return np.ascontiguousarray(img[::-1])


def write_folder(
    grid: GridMap, out: Path, meta: dict[str, Any], trajectory: np.ndarray, world: dict[str, Any]
) -> Path:
    """The map folder (map.yaml, map.pgm, meta.json, map.png, world.json: the world -> map
    transform), swapped into place whole."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        save_map_server(grid, tmp, "map")
        cv2.imwrite(str(tmp / "map.png"), picture(grid, trajectory))
        (tmp / "meta.json").write_text(json.dumps({**meta, "shape": list(grid.shape)}, indent=2))
        (tmp / "world.json").write_text(json.dumps(world, indent=2))
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def score(grid: GridMap, world_path: str, world_to_map: Rigid2D) -> tuple[float, int]:
    world = world_mod.load_world(world_path)
    truth = world_mod.ground_truth_map(world, 0.05, 0.27)  # FREE = reachable robot centres
    physical = world_mod.obstacle_map(world, 0.05)  # OCCUPIED = something below robot height
    s = score_map(
        grid,
        truth,
        _matrix(world_to_map),
        0.27,
        truth_navigable=truth.occ == 0,
        truth_obstacles=physical.occ == 100,
    )
    return s.iou, s.obstacle_cells_navigable


def _matrix(r: Rigid2D) -> np.ndarray:
    c, s = math.cos(r.yaw), math.sin(r.yaw)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = [r.tx, r.ty]
    return m


def run_explore(spec: ExploreSpec) -> ExploreResult:
    def say(text: str) -> None:
        if not spec.quiet:
            print(f"{'explore':>14} | {text}", flush=True)

    spec.out_dir.mkdir(parents=True, exist_ok=True)
    router = f"tcp/127.0.0.1:{free_port()}"
    mcap = fresh_recording(spec.out_dir, "explore")
    state_dir = spec.out_dir / f"state-{mcap.stem.removeprefix('explore-')}"
    log_path = mcap.with_suffix(".log")
    log = open(log_path, "w")

    values = {
        "router": router,
        "robot": spec.robot,
        "site": spec.site,
        "world": spec.world,
        "map": "",
        "state": str(state_dir),
        "recording": str(mcap),
    }
    extra = {"sim": ["--set", f"camera_width={spec.camera_width}", "--set", f"seed={spec.seed}"]}
    for name, args in spec.node_args.items():
        extra[name] = extra.get(name, []) + args
    stack = Stack(load_profile("explore"), values, out=Tee(log, spec.quiet), extra=extra)
    bus: Bus | None = None
    grid: GridMap | None = None
    ready_s = 0.0
    try:
        ready_s = start_ready(stack, spec.ready_timeout_s, say, f"router {router}; starting")
        bus = open_bus(router, spec.robot)
        watch = Watch(bus, spec.robot, say)
        while True:
            time.sleep(0.2)
            with watch.lock:
                st = watch.state
                span = (watch.truth[-1][0] - watch.truth[0][0]) / 1e9 if watch.truth else 0.0
            if st is not None and st["state"] in ("done", "failed"):
                break
            if span > spec.max_sim_s:
                say(f"stopped after {span:.0f} s of simulator time")
                break
        try:
            grid = fetch_map(bus, spec.site, 5.0)
        except MapUnavailable as e:
            say(f"no map from the mapper: {e}")
    finally:
        if bus is not None:
            bus.close()
        stack.close()
        log.close()
    with watch.lock:
        truth = np.array(watch.truth, dtype=np.float64).reshape(-1, 4)
        poses = np.array(watch.poses, dtype=np.float64).reshape(-1, 4)
        st = watch.state
    start = Rigid2D(truth[0, 1], truth[0, 2], truth[0, 3])  # the map frame: where it started
    to_map = start.inverse()
    goal_t = _first_motion_ns(truth)
    moving = truth[truth[:, 0] >= goal_t]
    explore_s = (moving[-1, 0] - moving[0, 0]) / 1e9 if len(moving) else 0.0
    dist = distance_driven(truth)
    ate, ate_al = pose_errors(poses, truth, to_map)
    iou, bad = score(grid, spec.world, to_map) if grid is not None else (0.0, -1)
    map_dir = None
    if grid is not None:
        out = (spec.map_out or spec.out_dir / "map").resolve()
        meta = {
            "kind": "explore",
            "world": spec.world,
            # as a built map's: source -> map, and the source's sidecar world -> source; here
            # the source is the run's own frame (Rigid2D.world_to_map reads the two)
            "transform": np.eye(4).tolist(),
            "source": {"path": str(out / "world")},
            "explore_s": explore_s,
            "distance_m": dist,
            "goals": st["goals"] if st else 0,
            "navigable_iou": iou,
            "obstacle_cells_navigable": bad,
            "ate_m": ate,
        }
        sidecar = {"transform": _matrix(to_map).tolist()}  # world -> map
        map_dir = write_folder(grid, out, meta, poses[:, 1:3], sidecar)
    scan = scan_3d(mcap, map_dir, spec, to_map, say) if spec.scan_3d and map_dir else {}
    res = ExploreResult(
        st["state"] if st else "none",
        st["reason"] if st else "",
        explore_s,
        dist,
        st["goals"] if st else 0,
        iou,
        bad,
        ate,
        ate_al,
        watch.collisions,
        map_dir,
        mcap,
        log_path,
        ready_s,
        scan,
        watch.walked_into,
    )
    mcap.with_suffix(".json").write_text(json.dumps(res.summary(), indent=2))
    return res


def scan_3d(
    mcap: Path, map_dir: Path, spec: ExploreSpec, to_map: Rigid2D, say: Any
) -> dict[str, Any]:
    """The TSDF map of the run (at the mapper's poses), carved by the mapper's map of the run
    and free where its rays saw free, into `<map_dir>-3d`, scored, with the volume's map alone scored beside it; {}
    with a note when the recording gives none."""
    from services.mapper.tsdf_run import integrate_recording

    out = map_dir.with_name(map_dir.name + "-3d")
    say(f"3-D scan: integrating the recording's depth frames at the mapper's poses -> {out}")
    try:
        run = integrate_recording(mcap, "pose", spec.robot)
    except LogFormatError as e:
        say(f"3-D scan: none ({e})")
        return {}
    with tempfile.TemporaryDirectory(prefix="volume-", dir=out.parent) as tmp:
        alone = _build_scored(run, Path(tmp) / "map", mcap, spec, to_map, None)
    if "error" in alone:
        say(f"3-D scan: {alone['error']}")
        return alone
    # the mapper's map: its rays carve what walked through the volume and say where the floor is
    fused = _build_scored(run, out, mcap, spec, to_map, map_dir / "map.yaml")
    if "error" in fused:
        say(f"3-D scan: {fused['error']}")
        return fused
    say(
        f"3-D scan: navigable IoU {fused['navigable_iou']:.3f}, "
        f"{fused['obstacle_cells_navigable']} obstacle cells navigable (the volume alone: "
        f"{alone['navigable_iou']:.3f}, {alone['obstacle_cells_navigable']}); {out}"
    )
    return {
        "map_dir": str(out),
        **fused,
        "volume_alone": alone,
        **run.summary(),
    }


def _build_scored(
    run: Any, out: Path, mcap: Path, spec: ExploreSpec, to_map: Rigid2D, occupancy: Path | None
) -> dict[str, Any]:
    """The run's cloud through the map pipeline into `out`, scored against the world."""
    from services.map_store.mapfolder import MapFolderError, load_map_folder
    from services.mapper.tsdf_run import build_map_folder

    code = build_map_folder(
        run, out, mcap, force=True, world_to_scan=_matrix(to_map), occupancy=occupancy
    )
    if code != 0:
        return {"error": f"the map pipeline failed (exit {code})"}
    try:
        grid = load_map_folder(out).grid
        world_to_scan_map = Rigid2D.world_to_map(out)  # the pipeline's frame, through the sidecar
    except (MapFolderError, FrameError) as e:
        return {"error": f"its map folder does not load ({e})"}
    iou, bad = score(grid, spec.world, world_to_scan_map)
    return {"navigable_iou": iou, "obstacle_cells_navigable": bad}


def _first_motion_ns(truth: np.ndarray) -> float:
    """When the robot first moved (truth), as the explorer's first goal turns it at once."""
    moved = np.hypot(truth[:, 1] - truth[0, 1], truth[:, 2] - truth[0, 2]) > 0.005
    turned = np.abs(np.angle(np.exp(1j * (truth[:, 3] - truth[0, 3])))) > 0.01
    idx = np.nonzero(moved | turned)[0]
    return float(truth[idx[0], 0]) if len(idx) else float(truth[0, 0])
