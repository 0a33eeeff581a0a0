"""The depth capture service: a driver's DepthFrames on the bus, plus the virtual laser scan.

    python -m services.depth_capture [bus flags] [--set driver=tum --set folder=PATH]

Inputs: the driver (`sim`: `kinbot/sim/<robot>/depth` from the simulator; `tum`: a folder;
`mcap`: a recording; `freenect`: a Kinect v1). Outputs: DepthFrame on `kinbot/<robot>/depth`,
RangeScan on `kinbot/<robot>/scan`. Sequence gaps of the source and frames this service had to
drop are counted in its stats (`gaps`, `dropped`), never lost silently.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from dataclasses import dataclass

from common import codec, service
from common.bus import Publisher
from common.errors import ValidationError
from common.messages import DepthFrame, RangeScan
from common.service import Context
from services.depth_capture.drivers import (
    CameraInfo,
    DepthDriver,
    DriverError,
    check_frame,
    make_driver,
)
from services.depth_capture.laser import depth_to_scan
from services.depth_capture.rest import RestGate


@dataclass(frozen=True)
class DepthCaptureConfig:
    driver: str = "sim"  # sim | tum | mcap | freenect
    folder: str = ""  # tum: the dataset folder
    recording: str = ""  # mcap: the recording
    loop: bool = False  # tum: start again at the end
    rate_hz: float = 30.0  # tum: frame rate when depth.txt gives none
    restamp: bool = True  # tum/mcap: stamp frames with the time they are published
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    min_range_m: float = 0.5
    max_range_m: float = 5.5
    height_m: float = 0.25
    forward_m: float = 0.0
    pitch_rad: float = 0.0
    publish_scan: bool = True
    scan_band_m: float = 0.06
    scan_beams: int = 0  # 0: one beam per central image column
    # the scan's floor_m and obstacle_m, which only the mapper reads (the explore profile)
    scan_map_fields: bool = False
    sim_queue_frames: int = 4
    # no frame from the driver for this long withdraws the health token until one comes
    stale_after_s: float = 1.0
    # frames per second while the robot stands still with nothing to do (rest.py; 0: always
    # every frame); below 1 / the obstacle watch's stale_after_s it would see stale depth
    idle_rate_hz: float = 4.0
    idle_state_timeout_s: float = 1.0  # navigator or motor state older: every frame

    def __post_init__(self) -> None:
        if not self.stale_after_s > 0:
            raise ValueError(f"stale_after_s must be > 0, got {self.stale_after_s}")
        RestGate(self.idle_rate_hz, self.idle_state_timeout_s)  # its checks

    def camera(self) -> CameraInfo:
        return CameraInfo(
            self.fx,
            self.fy,
            self.cx,
            self.cy,
            self.min_range_m,
            self.max_range_m,
            self.height_m,
            self.forward_m,
            self.pitch_rad,
        )


class Counts:
    def __init__(self) -> None:
        self.frames = 0
        self.gaps = 0
        self.dropped = 0
        self.last_seq: int | None = None
        self.last_frame_s = 0.0  # time.monotonic() of the last frame published

    def seen(self, seq: int) -> None:
        if self.last_seq is not None and seq > self.last_seq + 1:
            self.gaps += seq - self.last_seq - 1
        self.last_seq = seq
        self.frames += 1


def open_driver(cfg: DepthCaptureConfig, ctx: Context, counts: Counts) -> DepthDriver:
    if cfg.driver == "sim":
        q: queue.Queue[DepthFrame] = queue.Queue(cfg.sim_queue_frames)

        def on_frame(frame: DepthFrame, key: str) -> None:
            try:  # a frame whose array does not match its size is anyone's bug: refuse it here
                check_frame(frame, key)
            except DriverError as e:
                ctx.bus.counters.reject(key, ValidationError(str(e), "depth_frame"))
                return
            try:
                q.put_nowait(frame)
            except queue.Full:
                counts.dropped += 1

        ctx.bus.subscribe(f"kinbot/sim/{ctx.robot}/depth", "DepthFrame", on_frame)

        def source() -> DepthFrame | None:
            while not ctx.stop.is_set():
                try:
                    return q.get(timeout=0.1)
                except queue.Empty:
                    continue
            return None

        return make_driver("sim", source=source)
    if cfg.driver == "tum":
        return make_driver(
            "tum",
            folder=cfg.folder,
            camera=cfg.camera(),
            rate_hz=cfg.rate_hz,
            loop=cfg.loop,
            pace=True,
        )
    if cfg.driver == "mcap":
        return make_driver("mcap", path=cfg.recording, decode=codec.decode)
    if cfg.driver == "freenect":
        return make_driver("freenect", camera=cfg.camera())
    raise DriverError(f"unknown driver {cfg.driver!r}: choose sim, tum, mcap or freenect")


def follow_rest(cfg: DepthCaptureConfig, ctx: Context) -> RestGate:
    """The gate of frames at rest, fed by the navigator's and the wheels' states."""
    gate = RestGate(cfg.idle_rate_hz, cfg.idle_state_timeout_s)
    if cfg.idle_rate_hz > 0:
        ctx.bus.subscribe(
            ctx.bus.key("nav/state"),
            "NavState",
            lambda m, _k: gate.on_nav(m["state"], time.monotonic()),
        )
        ctx.bus.subscribe(
            ctx.bus.key("motor/state"),
            "MotorState",
            lambda m, _k: gate.on_motor(m["state"], time.monotonic()),
        )
    return gate


def run(cfg: DepthCaptureConfig, ctx: Context) -> None:
    counts = Counts()
    gate = follow_rest(cfg, ctx)
    ctx.extra_stats = lambda: {
        "frames": counts.frames,
        "gaps": counts.gaps,
        "dropped": counts.dropped,
        "skipped_at_rest": gate.skipped,
        "resting": gate.resting(time.monotonic()),
        "driver": cfg.driver,
    }
    try:
        driver = open_driver(cfg, ctx, counts)
    except DriverError as e:
        ctx.log.error("%s", e)
        raise SystemExit(2) from None
    depth_pub: Publisher[DepthFrame] = ctx.bus.publisher(ctx.bus.key("depth"), "DepthFrame")
    scan_pub: Publisher[RangeScan] = ctx.bus.publisher(ctx.bus.key("scan"), "RangeScan")
    ctx.log.info("publishing %s frames on %s", cfg.driver, depth_pub.key)

    def publish(frame: DepthFrame) -> None:
        counts.seen(int(frame["seq"]))  # a frame skipped at rest is no gap
        if not gate.admit(time.monotonic()):
            counts.last_frame_s = time.monotonic()  # the source is alive
            return
        if cfg.restamp and cfg.driver != "sim":
            frame["stamp_ns"] = time.time_ns()
        scan = (
            depth_to_scan(
                frame, cfg.scan_band_m, cfg.scan_beams or None, map_fields=cfg.scan_map_fields
            )
            if cfg.publish_scan
            else None
        )
        if scan is not None:
            scan_pub.schema.validate(scan)  # before anything goes out: a frame is sent whole or not
        # a simulator frame was validated against DepthFrame by the subscription, unchanged since
        depth_pub.put(frame, validated=cfg.driver == "sim")
        if scan is not None:
            scan_pub.put(scan, validated=True)
        counts.last_frame_s = time.monotonic()
        if not ctx.is_ready():
            ctx.ready()

    def pump() -> None:
        try:
            with driver:
                for frame in driver:
                    if ctx.stop.is_set():
                        break
                    try:  # one frame that cannot be turned into a scan is refused and skipped
                        publish(frame)
                    except (ValidationError, ValueError) as e:
                        ctx.bus.counters.reject(
                            source, ValidationError(f"no valid scan: {e}", "no_scan")
                        )
                    except Exception as e:  # noqa: BLE001
                        ctx.bus.counters.error("depth frame", e)
        except DriverError as e:
            ctx.log.error("%s", e)
        except Exception as e:  # noqa: BLE001 - report, then stop like a finished source
            ctx.bus.counters.error("depth pump", e)
        ctx.log.info(
            "source ended after %d frames (%d gaps, %d dropped)",
            counts.frames,
            counts.gaps,
            counts.dropped,
        )

    source = f"kinbot/sim/{ctx.robot}/depth" if cfg.driver == "sim" else f"the {cfg.driver} driver"
    ctx.waiting_for(f"first depth frame from {source}")
    worker = threading.Thread(target=pump, name="depth-pump", daemon=True)
    worker.start()
    while worker.is_alive() and not ctx.wait(0.2):
        age_s = time.monotonic() - counts.last_frame_s
        if ctx.is_ready() and age_s > cfg.stale_after_s:
            ctx.not_ready(f"no depth frame from {source} for {age_s:.1f} s")
    ctx.stop.set()
    worker.join(1.0)


def main(argv: list[str] | None = None) -> int:
    return service.main("depth_capture", DepthCaptureConfig, run, argv)


if __name__ == "__main__":
    sys.exit(main())
