"""The localiser service: the particle filter (`mcl.Localiser`) on the bus.

Threads (zenoh callbacks only store the message and wake the worker):
- the worker runs the filter on the *latest* scan, with the odometry pose at the scan's stamp
  (interpolated); a scan replaced before the worker got to it is dropped and counted;
- the ticker publishes the last estimate carried forward with the odometry since, whenever no
  pose went out for 1 / pose_rate_hz, so consumers get a fresh pose between scans;
- the map loader fetches a new map version and builds the next filter off the worker; the
  worker swaps it in, continuing from the old filter's particles (`Localiser.adopt`).

An odometry reset (the sequence number going back, or a jump of more than `odom_jump_m` between
two samples: the motor gateway restarted) clears the odometry buffer and rebases the filter and
the published pose on the new odom frame.

Every published PoseEstimate is the filter's estimate carried to the newest odometry sample, and
stamped with that sample's time (never going back), so poses from the worker and the ticker
form one monotonic stream.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from common import service
from common.bus import Publisher
from common.errors import ConfigError, ValidationError
from common.fleet import check_name
from common.gridmap import GridMap
from common.mapclient import MapFollower
from common.messages import (
    LocaliseGlobal,
    Odometry,
    PoseEstimate,
    PoseHint,
    RangeScan,
)
from common.odombuf import OdomBuffer, Pose, carry
from common.robots import RobotsOnSite
from common.service import Context
from common.waiting import Deadline
from services.localiser.mcl import Localiser, LocaliserConfig
from services.localiser.peers import without_peers
from services.localiser.savedpose import PoseFile, SavedPose


@dataclass(frozen=True)
class LocaliserServiceConfig:
    """The `localiser:` block of deploy/params.yaml."""

    site: str = "lab"
    seed: int = 0  # random seed of the filter
    pose_rate_hz: float = 12.0  # at least this many poses per second while data arrives
    idle_after_s: float = 1.0  # no odometry or scan for this long: stop the between-scan poses
    # wheels still (odometry not moving) for rest_after_s: poses at rest_pose_rate_hz (five
    # consumers take each; a pose at rest is the same pose), pose_rate_hz again at a motion
    rest_pose_rate_hz: float = 2.0
    rest_after_s: float = 1.0
    odom_max_gap_s: float = 0.25  # furthest odometry sample used for a scan's pose
    odom_wait_s: float = 0.1  # wait this long for odometry at or after a scan's stamp
    stale_scan_s: float = 0.5  # drop a scan this much older than the newest odometry
    map_timeout_s: float = 2.0  # one map query
    map_retry_s: float = 1.0  # longest pause between map queries (back-off from 0.5 s)
    odom_jump_m: float = 0.5  # a jump this large between two odometry samples is a reset
    # a stamp this far behind the newest sample is an odometry reset, not a late sample: the
    # buffer takes samples in stamp order, so one stamped in the future (a clock jump, a bad
    # message) would otherwise hold back every real one until its time came. Compared with the
    # odometry's own stamps, never with this machine's clock (robot and PC clocks may differ)
    odom_back_reset_s: float = 1.0
    blind_after_s: float = 3.0  # no scan filtered for this long: poses say converged=false
    min_hint_std_xy_m: float = 0.02  # a PoseHint spread is raised to at least this
    min_hint_std_deg: float = 1.0
    # the last converged pose is saved to <state_dir>/localiser-<robot>.json at save_rate_hz;
    # a restart resumes from it if it is at most resume_max_age_s old ("" saves nothing)
    state_dir: str = ""
    save_rate_hz: float = 2.0
    resume_max_age_s: float = 60.0
    resume_std_xy_m: float = 0.1  # spread of the resumed particles
    resume_std_deg: float = 3.0
    # a fleet's other robots (the launcher sets them): the beams that end within peer_body_m of
    # one's pose (at most peer_pose_fresh_s old) are left out of the filter (peers.py)
    peers: tuple[str, ...] = ()
    peer_body_m: float = 0.45  # from a robot's pose: its footprint's far corner and a margin
    peer_pose_fresh_s: float = 1.0
    filter: LocaliserConfig = field(default_factory=LocaliserConfig)

    def __post_init__(self) -> None:
        for name in (
            "pose_rate_hz",
            "idle_after_s",
            "rest_pose_rate_hz",
            "rest_after_s",
            "odom_max_gap_s",
            "map_timeout_s",
            "odom_jump_m",
            "blind_after_s",
            "save_rate_hz",
            "resume_std_xy_m",
            "resume_std_deg",
            "peer_body_m",
            "peer_pose_fresh_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.odom_wait_s < 0 or self.stale_scan_s <= 0 or self.map_retry_s < 0:
            raise ValueError("odom_wait_s and map_retry_s must be >= 0, stale_scan_s > 0")
        for peer in self.peers:
            check_name(peer)


class LocaliserNode:
    """State shared by the callbacks, the worker, the ticker and the map loader."""

    def __init__(self, cfg: LocaliserServiceConfig, ctx: Context) -> None:
        self.cfg = cfg
        self.ctx = ctx
        self.bus = ctx.bus
        self.log = ctx.log
        self.lock = threading.Lock()  # guards everything below up to `pub_lock`
        self.wake = threading.Condition(self.lock)
        self.odom = OdomBuffer()
        self.scan: RangeScan | None = None  # latest scan not yet taken by the worker
        self.hint: PoseHint | None = None
        self.go_global: LocaliseGlobal | None = None  # a LocaliseGlobal to act on
        self.next_loc: Localiser | None = None  # built by the map loader, swapped in by the worker
        self.rebase = False  # odometry was reset: the worker rebases the filter
        self.last_odom: Odometry | None = None
        # odom frames: `epoch` counts resets; the last pose of the previous frame and the first
        # of the current one join them
        self.epoch = 0
        self.joint: tuple[Pose, Pose] | None = None
        self.last_data_s = -math.inf  # monotonic time of the last odometry or scan
        self.last_moving_s = -math.inf  # ... of the last odometry that moved
        self.map_version = -1  # of the filter in use
        self.maps = MapFollower(
            self.bus,
            cfg.site,
            ctx.stop,
            ctx.log,
            cfg.map_timeout_s,
            min(0.5, cfg.map_retry_s),
            cfg.map_retry_s,
        )
        self.counts: dict[str, int] = dict.fromkeys(
            (
                "scans_in",
                "scans_filtered",
                "scans_at_rest",
                "scans_superseded",
                "scans_stale",
                "scans_no_odom",
                "scans_failed",
                "odom_in",
                "odom_out_of_order",
                "odom_resets",
                "hints",
                "global_restarts",
                "map_reloads",
                "poses_filtered",
                "poses_carried",
                "poses_blind",
                "poses_saved",
                "resumed",
                "beams_on_peers",
            ),
            0,
        )
        self.filter_ms_last = 0.0
        self.filter_ms_total = 0.0
        self._logged: set[str] = set()
        # the filter; only the worker touches it once threads run
        self.loc: Localiser | None = None
        # publishing: the estimate and the odometry pose it refers to
        self.pub_lock = threading.Lock()
        self.base: tuple[PoseEstimate, Pose | None, int] | None = None  # + odom epoch of ref
        self.latest: PoseEstimate | None = None  # last published PoseEstimate
        self.last_pub_s = -math.inf
        self.last_filter_s = time.monotonic()  # last filter step, hint or swap
        self.pub: Publisher[PoseEstimate] = self.bus.publisher(self.bus.key("pose"), "PoseEstimate")
        self.pose_file = PoseFile(cfg.state_dir, ctx.robot)
        self.to_save: SavedPose | None = None  # under pub_lock; written by the saver thread
        self.resume: SavedPose | None = None  # seeds the filter at the first scan (worker only)
        self.peers = RobotsOnSite(cfg.peer_body_m, cfg.peer_pose_fresh_s)

    # ---- callbacks (zenoh threads: store and wake) -----------------------------------------
    def on_odom(self, msg: Odometry, key: str) -> None:
        pose = (msg["x"], msg["y"], msg["theta"])
        with self.wake:
            prev = self.last_odom
            if prev is not None and (
                msg["seq"] < prev["seq"]
                or math.hypot(msg["x"] - prev["x"], msg["y"] - prev["y"]) > self.cfg.odom_jump_m
                or prev["stamp_ns"] - msg["stamp_ns"] > self.cfg.odom_back_reset_s * 1e9
            ):
                self.counts["odom_resets"] += 1
                self.odom = OdomBuffer()
                self.rebase = True
                self.epoch += 1
                self.joint = ((prev["x"], prev["y"], prev["theta"]), pose)
                self.log.warning("odometry reset (seq %d -> %d); rebasing", prev["seq"], msg["seq"])
            ok = self.odom.add(int(msg["stamp_ns"]), pose)
            self.counts["odom_in" if ok else "odom_out_of_order"] += 1
            moved = prev is None or (prev["x"], prev["y"], prev["theta"]) != pose
            if ok:
                self.last_odom = msg
            self.last_data_s = time.monotonic()
            if msg["moving"] or moved:
                self.last_moving_s = self.last_data_s
            self.wake.notify_all()

    def on_scan(self, msg: RangeScan, _key: str) -> None:
        with self.wake:
            self.counts["scans_in"] += 1
            if self.scan is not None:
                self.counts["scans_superseded"] += 1
            self.scan = msg
            self.last_data_s = time.monotonic()
            self.wake.notify_all()

    def on_hint(self, msg: PoseHint, key: str) -> None:
        grid = self.loc.grid if self.loc is not None else None
        if grid is not None and not grid.in_bounds(*grid.world_to_cell(msg["x"], msg["y"])):
            why = f"pose hint ({msg['x']:.2f}, {msg['y']:.2f}) is outside the map"
            self.bus.counters.reject(key, ValidationError(why, "hint_off_map"))
            return
        with self.wake:
            self.hint, self.go_global = msg, None  # the user's latest word wins
            self.wake.notify_all()

    def on_global(self, msg: LocaliseGlobal, _key: str) -> None:
        with self.wake:
            self.hint, self.go_global = None, msg
            self.wake.notify_all()

    def answer_pose(self, _req: Any, _key: str, _params: dict[str, str]) -> PoseEstimate | None:
        with self.pub_lock:
            # no pose yet: no reply
            return self.latest.copy() if self.latest is not None else None

    def stats(self) -> dict[str, Any]:
        with self.lock:
            out: dict[str, Any] = dict(self.counts)
            out["map_version"] = self.map_version
            out["filter_ms_last"] = self.filter_ms_last
            n = self.counts["scans_filtered"]
            out["filter_ms_mean"] = self.filter_ms_total / n if n else 0.0
        with self.pub_lock:
            if self.latest is not None:
                out["mode"] = self.latest["mode"]
                out["converged"] = self.latest["converged"]
                out["particles"] = self.latest["particles"]
        return out

    def _once(self, what: str, msg: str, *args: Any) -> None:
        if what not in self._logged:
            self._logged.add(what)
            self.log.warning(msg, *args)

    # ---- publishing ------------------------------------------------------------------------
    def publish(
        self,
        est: PoseEstimate | None,
        ref: Pose | None = None,
        epoch: int = 0,
        from_filter: bool = True,
    ) -> None:
        """Publish `est` (or the current base when None), whose odometry pose is `ref` in odom
        frame `epoch`, carried to the newest odometry."""
        with self.pub_lock:  # lock order: pub_lock, then lock
            with self.lock:
                newest = self.odom.newest()
                now_epoch, joint = self.epoch, self.joint
                seq = int(self.last_odom["seq"]) if self.last_odom is not None else -1
                map_version = self.map_version
            if est is not None:
                self.base = (est, ref, epoch)
            if self.base is None:
                return
            base, ref, epoch = self.base
            if ref is not None and epoch != now_epoch and joint is not None:
                # odometry was reset since: carry to the end of the old frame, go on in the new
                p = carry((base["x"], base["y"], base["theta"]), ref, joint[0])
                base = {**base, "x": p[0], "y": p[1], "theta": p[2]}
                ref = joint[1] if epoch == now_epoch - 1 else None
                self.base = (base, ref, now_epoch)
            out = base.copy()
            stamp = int(base["stamp_ns"])
            if newest is not None and ref is not None:
                x, y, th = carry((base["x"], base["y"], base["theta"]), ref, newest[1])
                out.update({"x": x, "y": y, "theta": th})
                stamp = max(stamp, newest[0])
            if self.latest is not None:
                stamp = max(stamp, int(self.latest["stamp_ns"]))
            out["stamp_ns"] = stamp
            now = time.monotonic()
            if from_filter:
                self.last_filter_s = now
            blind = now - self.last_filter_s > self.cfg.blind_after_s
            if blind:  # odometry only: fine to carry, not to be trusted as localised
                out.update({"converged": False, "confidence": 0.0})
            elif out["converged"]:
                at = newest[1] if newest is not None and ref is not None else None
                self.to_save = SavedPose(
                    (out["x"], out["y"], out["theta"]),
                    at,
                    seq if at is not None else -1,
                    map_version,
                    time.time_ns(),
                )
            self.pub.put(out)
            self.latest = out
            self.last_pub_s = now
        with self.lock:
            self.counts["poses_filtered" if from_filter else "poses_carried"] += 1
            self.counts["poses_blind"] += int(blind)

    # ---- worker ----------------------------------------------------------------------------
    def worker(self) -> None:
        while self.ctx.running():
            with self.wake:
                self.wake.wait_for(
                    lambda: (
                        self.scan is not None
                        or self.hint is not None
                        or self.go_global is not None
                        or self.next_loc is not None
                        or self.rebase
                        or self.ctx.stop.is_set()
                    ),
                    timeout=0.2,
                )
                scan, hint, nxt, rebase = self.scan, self.hint, self.next_loc, self.rebase
                go_global = self.go_global
                self.scan = self.hint = self.go_global = self.next_loc = None
                self.rebase = False
            try:
                if rebase:
                    self._rebase()
                if nxt is not None:
                    self._swap(nxt)
                if hint is not None:
                    self._hint(hint)
                if go_global is not None:
                    self._global(go_global)
                if scan is not None:
                    self._filter(scan)
            except Exception as e:  # noqa: BLE001 - a bug must not stop localising: counted, logged
                self.ctx.bus.counters.error("localiser worker", e)

    def _filter(self, scan: RangeScan) -> None:
        cfg = self.cfg
        stamp = int(scan["stamp_ns"])
        with self.wake:
            # odometry usually lags the scan a little: wait briefly for a sample at/after it
            self.wake.wait_for(
                lambda: (
                    ((n := self.odom.newest()) is not None and n[0] >= stamp)
                    or self.ctx.stop.is_set()
                ),
                timeout=cfg.odom_wait_s,
            )
            newest = self.odom.newest()
            epoch = self.epoch
            pose = self.odom.at(stamp, round(cfg.odom_max_gap_s * 1e9))
            # a reset while this scan waited for odometry: `pose` is in the new frame, so the
            # filter must take it as its new reference, not as motion from the old frame
            if self.rebase:
                self.rebase = False
                self._rebase()
            if newest is not None and newest[0] - stamp > cfg.stale_scan_s * 1e9:
                self.counts["scans_stale"] += 1
                return
            if pose is None:
                self.counts["scans_no_odom"] += 1
                self._once(
                    "no_odom",
                    "scan at %d ns has no odometry within %.2f s; dropped",
                    stamp,
                    cfg.odom_max_gap_s,
                )
                return
        assert self.loc is not None
        if self.resume is not None:
            self._resume(self.resume, pose)
        rest = self.loc.at_rest(pose)
        t0 = time.perf_counter()
        try:
            if rest and not self.loc.searched:
                self.loc.on_scan(scan, pose)  # only the sweep takes it (the newest of a pose)
            if not rest and self.cfg.peers:
                scan = self._without_peers(scan, pose, epoch)
            est = None if rest else self.loc.on_scan(scan, pose)
        except (ValueError, KeyError, TypeError) as e:
            with self.lock:
                self.counts["scans_failed"] += 1
            self._once(f"scan_{type(e).__name__}", "scan %d not usable: %s", scan.get("seq", -1), e)
            return
        if est is None:
            # standing still: the estimate stays; the ticker carries it at pose_rate_hz
            with self.pub_lock:
                self.last_filter_s = time.monotonic()
            with self.lock:
                self.counts["scans_at_rest"] += 1
            return
        ms = (time.perf_counter() - t0) * 1e3
        with self.lock:
            self.counts["scans_filtered"] += 1
            self.filter_ms_last = ms
            self.filter_ms_total += ms
        self.publish(est, pose, epoch)

    def _without_peers(self, scan: RangeScan, odom: Pose, epoch: int) -> RangeScan:
        """`scan` without the beams that end on another robot, placed by the converged estimate
        carried to the scan's odometry pose (none while the filter does not know where it is)."""
        with self.pub_lock:
            base = self.base
        if base is None:
            return scan
        est, ref, of_epoch = base
        if ref is None or of_epoch != epoch or not est["converged"]:
            return scan
        at = carry((est["x"], est["y"], est["theta"]), ref, odom)
        scan, dropped = without_peers(scan, at, self.peers, self.ctx.robot)
        if dropped:
            with self.lock:
                self.counts["beams_on_peers"] += dropped
        return scan

    def _resume(self, rec: SavedPose, odom: Pose) -> None:
        """Seed the filter from the saved pose, carried by the odometry since (same frame)."""
        assert self.loc is not None
        self.resume = None
        with self.lock:
            seq = int(self.last_odom["seq"]) if self.last_odom is not None else -1
        x, y, th = rec.now(odom, seq, self.cfg.odom_jump_m)
        self.loc.set_pose_hint(
            x, y, th, self.cfg.resume_std_xy_m, math.radians(self.cfg.resume_std_deg)
        )
        with self.lock:
            self.counts["resumed"] += 1
        self.log.info(
            "resuming from the saved pose x=%.2f y=%.2f theta=%.1f deg (%.1f s old)",
            x,
            y,
            math.degrees(th),
            rec.age_s(),
        )

    def _hint(self, hint: PoseHint) -> None:
        assert self.loc is not None
        self.resume = None  # the user's word wins
        cfg = self.cfg
        self.loc.set_pose_hint(
            float(hint["x"]),
            float(hint["y"]),
            float(hint["theta"]),
            max(float(hint["sigma_xy_m"]), cfg.min_hint_std_xy_m),
            max(float(hint["sigma_theta_rad"]), math.radians(cfg.min_hint_std_deg)),
        )
        with self.lock:
            self.counts["hints"] += 1
            newest = self.odom.newest()
            epoch = self.epoch
        self.log.info(
            "pose hint x=%.2f y=%.2f theta=%.1f deg",
            hint["x"],
            hint["y"],
            math.degrees(hint["theta"]),
        )
        # the hint is "now": it refers to the newest odometry pose
        self.publish(self.loc.estimate(), newest[1] if newest else None, epoch)

    def _global(self, msg: LocaliseGlobal) -> None:
        assert self.loc is not None
        self.resume = None
        self.loc.start_global()
        with self.lock:
            self.counts["global_restarts"] += 1
            newest = self.odom.newest()
            epoch = self.epoch
        self.log.info(
            "global localisation restarted%s", f": {msg['reason']}" if msg["reason"] else ""
        )
        self.publish(self.loc.estimate(), newest[1] if newest else None, epoch)

    def _swap(self, nxt: Localiser) -> None:
        """Use the filter built on a new map version, continuing from the current one."""
        assert self.loc is not None
        nxt.adopt(self.loc)
        self.loc = nxt
        with self.lock:
            self.map_version = nxt.grid.version
            self.counts["map_reloads"] += 1
        self.log.info(
            "map version %d loaded (%s, %d particles kept)",
            nxt.grid.version,
            nxt.mode,
            nxt.particles.shape[0],
        )

    def _rebase(self) -> None:
        """New odom frame: the filter takes the next scan's odometry as its reference (the
        published pose follows the frames itself, see `publish`)."""
        assert self.loc is not None
        self.loc.rebase_odometry()

    # ---- ticker ----------------------------------------------------------------------------
    def ticker(self) -> None:
        period = 1.0 / self.cfg.pose_rate_hz
        while self.ctx.running():
            now = time.monotonic()
            with self.lock:
                resting = now - self.last_moving_s > self.cfg.rest_after_s
            with self.pub_lock:
                due = self.last_pub_s + (1.0 / self.cfg.rest_pose_rate_hz if resting else period)
            if now < due:  # at most a period: a motion ends the rest rate at once
                self.ctx.wait(min(due - now, period))
                continue
            with self.lock:
                active = now - self.last_data_s <= self.cfg.idle_after_s
            if active:
                try:
                    self.publish(None, from_filter=False)
                except Exception as e:  # noqa: BLE001 - keep ticking; counted and logged
                    self.ctx.bus.counters.error("localiser ticker", e)
                    self.ctx.wait(period)
            else:
                self.ctx.wait(period)

    # ---- saver -----------------------------------------------------------------------------
    def saver(self) -> None:
        """Write the latest converged pose at most save_rate_hz (off the publishing path: an
        fsync may take a while on a busy disk)."""
        written: SavedPose | None = None
        while not self.ctx.wait(1.0 / self.cfg.save_rate_hz):
            with self.pub_lock:
                rec = self.to_save
            if rec is None or rec is written:
                continue
            try:
                self.pose_file.save(rec)
            except OSError as e:
                self.ctx.bus.counters.error("localiser pose file", e)
                continue
            written = rec
            with self.lock:
                self.counts["poses_saved"] += 1

    def load_saved(self) -> None:
        """Resume from the saved pose if it is recent, else localise globally (as before)."""
        rec = self.pose_file.load()
        if rec is None:
            return
        if rec.age_s() > self.cfg.resume_max_age_s:
            self.log.info(
                "saved pose is %.0f s old (over %.0f s): localising globally",
                rec.age_s(),
                self.cfg.resume_max_age_s,
            )
            return
        self.resume = rec

    # ---- map loader ------------------------------------------------------------------------
    def build(self, grid: GridMap) -> Localiser:
        return Localiser(grid, self.cfg.filter, self.cfg.seed)

    def map_loader(self) -> None:
        """Each newer map version: a filter built on it, handed to the worker."""
        while (grid := self.maps.next_map()) is not None:
            try:
                loc = self.build(grid)
            except ValueError as e:  # refused: the filter in use stays
                self.log.error("map version %d not usable: %s", grid.version, e)
                continue
            except Exception as e:  # noqa: BLE001 - keep the loader; counted and logged
                self.ctx.bus.counters.error("localiser map loader", e)
                continue
            with self.wake:
                self.next_loc = loc
                self.wake.notify_all()


def run(cfg: LocaliserServiceConfig, ctx: Context) -> None:
    bus = ctx.bus
    node = LocaliserNode(cfg, ctx)
    ctx.extra_stats = node.stats
    ctx.waiting_for(f"map from kinbot/site/{cfg.site}/map")
    grid = node.maps.next_map()
    if grid is None:
        return
    ctx.waiting_for(f"particle filter built on map version {grid.version}")
    try:
        node.loc = node.build(grid)
    except ValueError as e:
        raise ConfigError(f"map of site {cfg.site!r} not usable: {e}") from None
    ctx.log.info(
        "map version %d loaded (%d x %d cells, %.3f m)",
        grid.version,
        grid.shape[1],
        grid.shape[0],
        grid.resolution_m,
    )
    node.load_saved()
    threads = [
        threading.Thread(target=node.worker, name="localiser-worker", daemon=True),
        threading.Thread(target=node.ticker, name="localiser-ticker", daemon=True),
        threading.Thread(target=node.map_loader, name="localiser-map", daemon=True),
    ]
    if node.pose_file.path is not None:
        threads.append(threading.Thread(target=node.saver, name="localiser-save", daemon=True))
    for t in threads:
        t.start()
    bus.queryable(bus.key("pose"), "PoseEstimate", node.answer_pose)
    bus.subscribe(bus.key("odom"), "Odometry", node.on_odom)
    bus.subscribe(bus.key("scan"), "RangeScan", node.on_scan)
    bus.subscribe(bus.key("pose/hint"), "PoseHint", node.on_hint)
    bus.subscribe(bus.key("pose/global"), "LocaliseGlobal", node.on_global)
    for peer in cfg.peers:
        if peer != ctx.robot:
            bus.subscribe(f"kinbot/{peer}/pose", "PoseEstimate", node.peers.follow(peer))
    with node.lock:  # from here on the stats show the map: everything is declared
        node.map_version = grid.version
    ctx.log.info("localising (site %s)", cfg.site)
    ctx.ready()  # map loaded, filter built, pose queryable and inputs declared
    ctx.wait()
    with node.wake:
        node.wake.notify_all()
    deadline = Deadline(1.2)
    for t in threads:
        t.join(deadline.remaining())


def main(argv: list[str] | None = None) -> int:
    return service.main("localiser", LocaliserServiceConfig, run, argv)
