"""`serve`: the map store service.

    python -m services.map_store serve --map maps/NAME [--state DIR] [bus flags] [--set site=lab]

Inputs → outputs:
- queryable `kinbot/site/<site>/map` (MapRequest → Map): grid, resolution, origin, version and
  the layers asked for (`occ`; `navigable` for the requested robot radius, repeated with it);
- queryable `kinbot/site/<site>/map/patch` (MapPatch → PatchReply): applies a static obstacle (or
  a reset) and replies only once it is durable; a refused patch gets ok=false with code + reason;
  a request with no field at all (a probe) gets ok=false, code EMPTY, without a warning;
- `kinbot/site/<site>/map/version` (MapVersion): on every change and every `announce_period_s`.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common import schemas, service
from common.bus import Publisher
from common.gridmap import GridMap
from common.mapreply import map_reply
from common.messages import Map, MapPatch, MapRequest, MapVersion, PatchReply
from common.robots import RobotsOnSite
from common.service import Context
from services.map_store.store import MapStore, PatchError, StoreConfig, StoreError


@dataclass(frozen=True)
class MapStoreConfig:
    site: str = "lab"
    robot_radius_m: float = 0.27
    snapshot_every: int = 64
    max_patch_area_m2: float = 4.0
    max_patch_points: int = 200_000
    announce_period_s: float = 1.0
    # the robots whose poses it follows, so that no patch lands on one (common/robots.py); () = its
    # own --robot (whose own patches never count as landing on itself)
    robots: tuple[str, ...] = ()
    robot_body_m: float = 0.45  # from a robot's pose: its footprint's far corner and a margin
    robot_pose_fresh_s: float = 2.0  # an older pose no longer says where the robot is

    def __post_init__(self) -> None:  # from_dict names the file and block on ValueError
        checks = {
            "robot_radius_m": 0.0 <= self.robot_radius_m <= 5.0,
            "snapshot_every": self.snapshot_every >= 1,
            "max_patch_area_m2": self.max_patch_area_m2 > 0,
            "max_patch_points": self.max_patch_points >= 1,
            "announce_period_s": 0.0 < self.announce_period_s <= 3600.0,
            "robot_body_m": 0.0 <= self.robot_body_m <= 5.0,
            "robot_pose_fresh_s": self.robot_pose_fresh_s > 0,
        }
        for key, ok in checks.items():
            if not ok:
                raise ValueError(f"{key} = {getattr(self, key)} is out of range")


class MapService:
    """Adapts a MapStore to the bus (no zenoh here: the Bus may be in memory)."""

    def __init__(self, store: MapStore, cfg: MapStoreConfig, ctx: Context) -> None:
        self.store, self.cfg, self.ctx = store, cfg, ctx
        self._grid = store.grid()
        self._lock = threading.Lock()
        self.patches = 0
        self.refused = 0
        self.probes = 0  # empty requests answered (someone asking whether the store is there)
        self._empty = schemas.get("MapPatch").validate({})  # what a request with no field is
        self._logged: set[str] = set()  # refusal codes already logged as warnings
        site = f"kinbot/site/{cfg.site}"
        self._version_pub: Publisher[MapVersion] = ctx.bus.publisher(
            f"{site}/map/version", "MapVersion"
        )
        ctx.bus.queryable(f"{site}/map", "Map", self.on_map, request_schema="MapRequest")
        ctx.bus.queryable(
            f"{site}/map/patch", "PatchReply", self.on_patch, request_schema="MapPatch"
        )
        self.robots = RobotsOnSite(cfg.robot_body_m, cfg.robot_pose_fresh_s)
        for r in cfg.robots or (ctx.robot,):
            ctx.bus.subscribe(f"kinbot/{r}/pose", "PoseEstimate", self.robots.follow(r))

    def current(self) -> GridMap:
        with self._lock:
            return self._grid

    def announce(self, reason: str = "") -> None:
        g = self.current()
        self._version_pub.put(
            {
                "stamp_ns": time.time_ns(),
                "site": self.cfg.site,
                "version": g.version,
                "reason": reason,
            }
        )

    def on_map(self, req: MapRequest | None, _key: str, _params: dict[str, str]) -> Map:
        assert req is not None
        return map_reply(self.current(), self.cfg.site, req)

    def _refuse(self, req: Any, code: str, message: str) -> PatchReply:
        """A PatchReply with ok=false; the first refusal of each code is logged as a warning."""
        self.refused += 1
        robot = req.get("robot") if isinstance(req, dict) else None
        level = logging.DEBUG if code in self._logged else logging.WARNING
        self._logged.add(code)
        self.ctx.log.log(level, "refused patch from %r: %s: %s", robot, code, message)
        return self._reply_refused(code, message)

    def _reply_refused(self, code: str, message: str) -> PatchReply:
        return {
            "stamp_ns": time.time_ns(),
            "ok": False,
            "version": self.store.version,
            "code": code,
            "reason": message[:2000],
        }

    def on_patch(self, req: MapPatch | None, _key: str, _params: dict[str, str]) -> PatchReply:
        if req == self._empty:  # asks for nothing: a readiness probe, not a bad patch
            self.probes += 1
            return self._reply_refused("EMPTY", "the request holds no patch")
        try:
            if not isinstance(req, dict):
                raise PatchError("BAD_FIELD", "the request must be a MapPatch mapping")
            if req.get("op", "add") == "reset":
                if req.get("polygon") is not None or req.get("points") is not None:
                    raise PatchError("BAD_FIELD", "a reset carries no polygon or points")
                version = self.store.reset(req.get("robot", ""), req.get("reason") or "reset")
                why = f"reset by {req.get('robot')}"
            else:
                self._not_on_a_robot(req)
                version = self.store.apply(req)
                why = f"patch from {req.get('robot')}: {req.get('reason', '')}"
        except PatchError as e:
            return self._refuse(req, e.code, e.message)
        except (OSError, StoreError) as e:  # the journal could not be written: nothing changed
            return self._refuse(req, "STORE_ERROR", f"the patch could not be stored: {e}")
        except Exception as e:  # one odd request must not stop the service
            self.ctx.log.exception("patch failed")
            return self._refuse(req, "INTERNAL", f"{type(e).__name__}: {e}")
        with self._lock:
            self._grid = self.store.grid()
        self.patches += 1
        self.ctx.log.info("map version %d (%s)", version, why)
        self.announce(why)
        return {
            "stamp_ns": time.time_ns(),
            "ok": True,
            "version": version,
            "code": "OK",
            "reason": "",
        }

    def _not_on_a_robot(self, req: MapPatch) -> None:
        polygon = req.get("polygon")
        on = self.robots.under(polygon, str(req.get("robot", ""))) if polygon else None
        if on is not None:
            robot, x, y = on
            raise PatchError(
                "ON_ROBOT", f"the patch reaches robot {robot} at ({x:.2f}, {y:.2f}): not static"
            )


def run(cfg: MapStoreConfig, ctx: Context, map_path: Path, state_dir: Path) -> None:
    scfg = StoreConfig(
        robot_radius_m=cfg.robot_radius_m,
        snapshot_every=cfg.snapshot_every,
        max_patch_area_m2=cfg.max_patch_area_m2,
        max_patch_points=cfg.max_patch_points,
    )
    ctx.waiting_for(f"map {map_path} and its journal in {state_dir} loaded")
    store = MapStore.open(map_path, state_dir, scfg)
    if store.recovered_torn is not None:
        ctx.log.warning(
            "the journal's last record was torn (a killed writer); kept the valid "
            "records, the torn bytes are in %s",
            store.recovered_torn,
        )
    try:
        svc = MapService(store, cfg, ctx)
        g = svc.current()
        ctx.extra_stats = lambda: {
            "version": svc.current().version,
            "patches": svc.patches,
            "refused": svc.refused,
            "probes": svc.probes,
        }
        ctx.log.info(
            "serving %s (%dx%d at %.3f m, version %d) for site %s from %s",
            map_path,
            g.shape[1],
            g.shape[0],
            g.resolution_m,
            g.version,
            cfg.site,
            state_dir,
        )
        svc.announce("start")
        ctx.ready()  # map loaded, map and patch queryables declared
        while not ctx.wait(cfg.announce_period_s):
            svc.announce()
    finally:
        store.close()


def add_serve(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("serve", help="serve a map, apply patches durably")
    p.add_argument("--map", type=Path, required=True, help="map folder or map_server YAML")
    p.add_argument("--state", type=Path, help="journal + snapshots (default: MAP/state)")
    service.add_service_args(p)
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    map_path: Path = args.map
    state = args.state or (map_path if map_path.is_dir() else map_path.parent) / "state"

    def go(cfg: MapStoreConfig, ctx: Context) -> None:
        try:
            run(cfg, ctx, map_path, state)
        except StoreError as e:
            ctx.log.error("%s", e)
            raise SystemExit(2) from None

    return service.run_service("map_store", MapStoreConfig, go, args)
