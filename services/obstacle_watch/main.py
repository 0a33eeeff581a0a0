"""`python -m services.obstacle_watch [bus flags]`: the obstacle watch service.

Subscribes kinbot/<robot>/depth, path, pose, odom, motor/state, motor/cmd; publishes ObstacleEvent on
kinbot/<robot>/obstacle for every processed frame that says something new (a corridor that stays
clear goes out at `event_rate_hz`, the watch's heartbeat; "stale" events at that rate while
frames are missing), MotionCommand "pause" on kinbot/<robot>/motor/cmd, and sends MapPatch
queries to kinbot/site/<site>/map/patch. Frames are processed on one worker thread, newest
first: a frame that arrives while the previous one is still being processed replaces the
waiting one (counted as `frames_dropped`), so the watch never falls behind the camera.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

from common import service
from common.bus import Publisher, Reply
from common.errors import ValidationError
from common.messages import (
    DepthFrame,
    MapPatch,
    MotionCommand,
    MotorState,
    ObstacleEvent,
    Odometry,
    PatchReply,
    Path,
    PoseEstimate,
)
from common.service import Context

from . import corridor, points
from .watch import ObstacleWatch, Step, WatchParams


@dataclass(frozen=True)
class ObstacleWatchConfig(WatchParams):
    """The `obstacle_watch:` block of deploy/params.yaml (WatchParams + the service's own)."""

    site: str = "lab"
    # an unchanged clear corridor is reported this often (every other event at once), and
    # "stale" events while no frame comes
    event_rate_hz: float = 10.0
    patch_timeout_s: float = 5.0  # wait this long for the map store to make a patch durable


class WatchService:
    """The wiring: callbacks hand data to one worker thread that owns the ObstacleWatch."""

    def __init__(self, cfg: ObstacleWatchConfig, ctx: Context) -> None:
        self.cfg, self.ctx, self.bus = cfg, ctx, ctx.bus
        self.watch = ObstacleWatch(cfg, robot=ctx.robot, start_s=time.monotonic())
        self.lock = threading.Lock()
        self.frame_ready = threading.Event()
        self._frame: DepthFrame | None = None
        self.dropped = 0
        self.errors = 0
        self.patch_failures = 0
        self.last_ms = 0.0
        self.total_ms = 0.0
        self.last_state = ""
        self.period_s = 1.0 / max(cfg.event_rate_hz, 0.1)  # the heartbeat's, and stale events'
        self.last_sent: tuple[str, int] | None = None  # (state, segment) of the last event
        self.last_sent_s = -1e18
        self.events_held = 0  # clear events not sent (the heartbeat's rate is enough)
        self.events: Publisher[ObstacleEvent] = self.bus.publisher(
            self.bus.key("obstacle"), "ObstacleEvent", express=True
        )
        self.motor: Publisher[MotionCommand] = self.bus.publisher(
            self.bus.key("motor/cmd"), "MotionCommand", express=True
        )

    # ------------------------------------------------------------ zenoh threads: keep short
    def on_depth(self, msg: DepthFrame, key: str) -> None:
        shape = msg["depth_mm"].shape
        if shape != (msg["height"], msg["width"]):  # the schema cannot say so
            why = f"depth_mm shape {shape} != (height, width) ({msg['height']}, {msg['width']})"
            self.bus.counters.reject(key, ValidationError(why, "depth_frame"))
            return
        with self.lock:
            if self._frame is not None:
                self.dropped += 1
            self._frame = msg
        self.frame_ready.set()

    def on_path(self, msg: Path, _key: str) -> None:
        with self.lock:
            self.watch.on_path(msg)

    def on_pose(self, msg: PoseEstimate, _key: str) -> None:
        with self.lock:
            self.watch.on_pose(msg)

    def on_odom(self, msg: Odometry, _key: str) -> None:
        with self.lock:
            self.watch.on_odom(msg)

    def on_motor(self, msg: MotorState, _key: str) -> None:
        with self.lock:
            self.watch.on_motor(msg)

    def on_command(self, msg: MotionCommand, _key: str) -> None:
        with self.lock:
            self.watch.on_command(msg)

    # ------------------------------------------------------------ worker
    def loop(self) -> None:
        period = self.period_s
        while self.ctx.running():
            with self.lock:
                due = self.watch.stale_due_s()
            # wake at the moment frames turn stale, not up to a period after it
            wait_s = period if due is None else min(period, max(0.0, due - time.monotonic()))
            got = self.frame_ready.wait(wait_s)
            self.frame_ready.clear()
            with self.lock:
                frame, self._frame = self._frame, None
            try:
                if got and frame is not None:
                    t0 = time.perf_counter()
                    with self.lock:
                        step: Step | None = self.watch.on_frame(frame, time.monotonic())
                    self.last_ms = (time.perf_counter() - t0) * 1e3
                    self.total_ms += self.last_ms
                else:
                    with self.lock:
                        step = self.watch.check_stale(time.monotonic(), time.time_ns())
                if step is not None:
                    self.apply(step)
            except Exception as e:  # noqa: BLE001 - a bad frame must not stop the watch
                self.errors += 1
                self.bus.counters.error("obstacle watch frame", e)

    def apply(self, step: Step) -> None:
        if step.pause:
            self.motor.put({"stamp_ns": time.time_ns(), "id": 0, "kind": "pause", "magnitude": 0})
        if self.due(step, time.monotonic()):
            self.events.put(step.event)
        else:
            self.events_held += 1
        state = step.event["state"]
        if state != self.last_state:
            self.ctx.log.info(
                "obstacle %s",
                state,
                extra={
                    "fields": {
                        "distance_m": f"{step.event['distance_m']:.2f}",
                        "points": step.event["points"],
                        "reason": repr(step.event.get("reason", "")),
                    }
                },
            )
            self.last_state = state
        if step.patch is not None:
            threading.Thread(
                target=self.send_patch, args=(step.patch,), daemon=True, name="patch"
            ).start()

    def due(self, step: Step, now_s: float) -> bool:
        """Whether this step's event goes out: every one but a clear corridor that was clear on
        the same segment at the last event, which goes out at `event_rate_hz` (three consumers
        take each event; the navigator needs one within its watch_timeout_s)."""
        ev = step.event
        sent = (str(ev["state"]), int(ev["segment"]))
        quiet = sent[0] == "clear" and sent == self.last_sent and step.patch is None
        if quiet and now_s - self.last_sent_s < self.period_s:
            return False
        self.last_sent, self.last_sent_s = sent, now_s
        return True

    def send_patch(self, patch: MapPatch) -> None:
        key = f"kinbot/site/{self.cfg.site}/map/patch"
        replies: list[Reply[PatchReply]]
        try:
            replies = self.bus.get(key, "PatchReply", patch, "MapPatch", self.cfg.patch_timeout_s)
        except Exception as e:  # noqa: BLE001 - a failed patch is logged, the watch goes on
            replies = []
            self.bus.counters.error("map patch", e)
        ok = [r.msg for r in replies if r.msg is not None and r.msg["ok"]]
        if ok:
            self.ctx.log.info("map patch applied, map version %d", ok[0]["version"])
            return
        self.patch_failures += 1
        why = (
            "; ".join(r.error or (r.msg["reason"] if r.msg else "") for r in replies) or "no reply"
        )
        self.ctx.log.warning("map patch not applied on %s: %s", key, why)

    def stats(self) -> dict[str, Any]:
        w = self.watch
        return {
            "frames": w.frames,
            "frames_dropped": self.dropped,
            "clear_events_held": self.events_held,
            "pauses": w.pauses,
            "patches": w.patches,
            "patch_failures": self.patch_failures,
            "stale_paths": w.stale_paths,
            "frame_errors": self.errors,
            "last_frame_ms": self.last_ms,
            "mean_frame_ms": self.total_ms / w.frames if w.frames else 0.0,
            "state": w.classifier.state,
            "stale": w.stale,
            "floor_refits": w.floor_refits,
            "floor_fits": w.floor_fits,
            "floor": dict(zip("abc", w.floor, strict=True)),
            "floor_fit": (w.floor_fit.reason or "ok") if w.floor_fit else "",
        }


def warm_up() -> None:
    """Load (or compile) the watch's numba code: the corridor check and the band table."""
    corridor.warm_up()
    points.warm_up()


def run(cfg: ObstacleWatchConfig, ctx: Context) -> None:
    ctx.waiting_for("the corridor check and the band compiled (numba cache)")
    warm_up()  # at once when the start gate's preload did it
    svc = WatchService(cfg, ctx)
    bus = ctx.bus
    bus.subscribe(bus.key("path"), "Path", svc.on_path)
    bus.subscribe(bus.key("pose"), "PoseEstimate", svc.on_pose)
    bus.subscribe(bus.key("odom"), "Odometry", svc.on_odom)
    bus.subscribe(bus.key("motor/state"), "MotorState", svc.on_motor)
    bus.subscribe(bus.key("motor/cmd"), "MotionCommand", svc.on_command)
    bus.subscribe(bus.key("depth"), "DepthFrame", svc.on_depth)
    ctx.extra_stats = svc.stats
    worker = threading.Thread(target=svc.loop, name="obstacle-watch", daemon=True)
    worker.start()
    ctx.log.info("watching kinbot/%s/depth", ctx.robot)
    ctx.ready()  # compiled, subscribed, worker running (it needs no map)
    ctx.wait()
    svc.frame_ready.set()
    worker.join(1.0)


def main(argv: list[str] | None = None) -> int:
    return service.main("obstacle_watch", ObstacleWatchConfig, run, argv, preload=warm_up)
