"""`python -m evaluation.obstacle_check DEPTH ...`: what the watch sees in one depth frame.

For each corridor heading (deg, robot frame, a straight corridor of `range_m` from the rotation
centre) it runs the watch's own floor refit, height band and corridor check on the frame and
says blocked or clear, the distance along the corridor and the point count. One frame: the
persistence over frames (`persist_frames`) is not applied. Bad input: one line, exit 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TypeVar

import numpy as np

from common import config
from common.errors import ConfigError
from common.messages import DepthFrame
from evaluation.obstacle_check.depthfile import Depth, DepthFileError, read_mcap, read_pcd, read_png
from evaluation.obstacle_check.mountfit import Mount, NoFloor, camera_points, fit_mount
from services.obstacle_watch.points import CameraGeometry, projector_for

if TYPE_CHECKING:
    from services.obstacle_watch.watch import ObstacleWatch, WatchParams

T = TypeVar("T")


class BadInput(ValueError):
    pass


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse prints usage too)
        raise BadInput(message)


def floats(text: str, n: tuple[int, ...], what: str) -> list[float]:
    try:
        vals = [float(t) for t in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in n or not all(math.isfinite(v) for v in vals):
        raise BadInput(f"{what} must be {' or '.join(map(str, n))} numbers a,b,..., got {text!r}")
    return vals


def headings(text: str) -> list[float]:
    """'-30:30:5' (start:stop:step deg, both ends included), '0' or '-10,0,10'."""
    if ":" in text:
        parts = floats(text.replace(":", ","), (3,), "--headings start:stop:step")
        lo, hi, step = parts
        if step <= 0 or hi < lo or (hi - lo) / step > 360:
            raise BadInput(f"--headings {text!r}: need start <= stop and 0 < step (<= 361 values)")
        out = [lo + k * step for k in range(math.floor((hi - lo) / step + 1e-9) + 1)]
    else:
        out = floats(text, tuple(range(1, 362)), "--headings")
    if any(abs(h) > 180 for h in out):
        raise BadInput(f"--headings {text!r}: headings must lie within -180..180 deg")
    return out


def join_values(argv: list[str]) -> list[str]:
    """`--headings -30:30:5` as `--headings=-30:30:5`: argparse takes a value starting with
    '-' for an option."""
    out, it = [], iter(argv)
    for arg in it:
        if arg in ("--headings", "--mount", "--intrinsics", "--at", "--depth-scale"):
            arg = f"{arg}={next(it, '')}"
        out.append(arg)
    return out


def parse(argv: list[str]) -> argparse.Namespace:
    p = Parser(prog="python -m evaluation.obstacle_check", description=__doc__)
    p.add_argument("depth", nargs="?", type=Path, help="16-bit PNG (mm) or organised PCD")
    p.add_argument("--mcap", type=Path, help="a recording: its DepthFrame at --at")
    p.add_argument("--at", type=float, default=0.0, help="seconds after the recording's start")
    p.add_argument("--robot", default="", help="the robot of the MCAP depth key (default: any)")
    p.add_argument("--intrinsics", help="fx,fy,cx,cy (px)")
    p.add_argument("--mount", help="height_m,pitch_deg[,roll_deg] or auto")
    p.add_argument("--headings", default="-30:30:5", help="deg: start:stop:step or a,b,c")
    p.add_argument("--depth-scale", type=float, default=0.001, help="PNG: metres per unit")
    p.add_argument("--params", type=Path, default=config.PARAMS, help="parameters file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--png", type=Path, help="write an overlay of floor, band and hits here")
    a = p.parse_args(join_values(argv))
    if (a.depth is None) == (a.mcap is None):
        raise BadInput("give either DEPTH or --mcap FILE --at SECONDS")
    if not (a.depth_scale > 0 and math.isfinite(a.depth_scale)):
        raise BadInput(f"--depth-scale must be > 0, got {a.depth_scale}")
    if not (a.at >= 0 and math.isfinite(a.at)):
        raise BadInput(f"--at must be >= 0 s, got {a.at}")
    a.heading_list = headings(a.headings)
    if a.intrinsics is not None:
        k = floats(a.intrinsics, (4,), "--intrinsics fx,fy,cx,cy")
        if k[0] <= 0 or k[1] <= 0:
            raise BadInput(f"--intrinsics: fx and fy must be > 0, got {a.intrinsics!r}")
        a.intrinsics = tuple(k)
    if a.mount is not None and a.mount != "auto":
        m = floats(a.mount, (2, 3), "--mount height_m,pitch_deg[,roll_deg]")
        if not (0 < m[0] <= 10 and -90 < m[1] < 90 and (len(m) < 3 or abs(m[2]) < 45)):
            raise BadInput(
                f"--mount {a.mount!r}: need 0 < height <= 10 m, |pitch| < 90, |roll| < 45"
            )
        a.mount = Mount(m[0], m[1], m[2] if len(m) == 3 else 0.0)
    return a


def load_depth(a: argparse.Namespace) -> Depth:
    if a.mcap is not None:
        return read_mcap(a.mcap, a.at, a.robot)
    path: Path = a.depth
    if path.suffix.lower() == ".pcd":
        return read_pcd(path)
    if path.suffix.lower() == ".png":
        return read_png(path, a.depth_scale)
    raise BadInput(f"{path}: DEPTH must be a .png or .pcd file")


@dataclass
class Camera:
    g: CameraGeometry
    mount: Mount
    source: str  # where the mount came from


def params_of(cls: type[T], service: str, path: Path) -> T:
    """The fields of `cls` from the `service:` block (the service's other keys are left to
    the service, which checks them; importing it would start zenoh)."""
    block = config.read_params(path).get(service) or {}
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    return config.from_dict(
        cls, {k: v for k, v in block.items() if k in names}, f"{path}:{service}"
    )


def camera(a: argparse.Namespace, depth: Depth) -> Camera:
    from services.depth_capture.drivers import CameraInfo

    cam = params_of(CameraInfo, "depth_capture", a.params)
    h, w = depth.depth_mm.shape
    frame = depth.frame
    if a.intrinsics is not None:
        fx, fy, cx, cy = a.intrinsics
    elif depth.intrinsics is not None:
        fx, fy, cx, cy = depth.intrinsics
    else:  # the parameters, given for 640 px wide
        s = w / 640
        fx, fy, cx, cy = cam.fx * s, cam.fy * s, cam.cx * s, cam.cy * s
    lo, hi = cam.min_range_m, cam.max_range_m
    forward, source = cam.forward_m, "parameters"
    mount = Mount(cam.height_m, math.degrees(cam.pitch_rad))
    if frame is not None:
        m = frame["mount"]
        lo, hi = float(frame["min_range_m"]), float(frame["max_range_m"])
        mount = Mount(float(m["height_m"]), math.degrees(float(m["pitch_rad"])))
        forward, source = float(m["forward_m"]), "the DepthFrame"
    if isinstance(a.mount, Mount):
        mount, source = a.mount, "--mount"
    elif a.mount == "auto":
        mount = fit_mount(camera_points(depth.depth_mm, fx, fy, cx, cy), seed=0)
        source = "auto: the floor in this frame"
    g = CameraGeometry(
        w, h, fx, fy, cx, cy, mount.height_m, forward, math.radians(mount.pitch_deg), lo, hi
    )
    return Camera(g, mount, source)


def floor_report(watch: ObstacleWatch, g: CameraGeometry) -> dict[str, Any]:
    """The floor the band was measured from, as the camera's height and pitch above it."""
    a, b, c = watch.floor
    fit = watch.floor_fit
    fitted = bool(fit is not None and fit.ok)
    height = (g.height_m - a * g.forward_m - c) / math.sqrt(1 + a * a + b * b)
    return {
        "height_m": round(height, 4),
        "pitch_deg": round(math.degrees(g.pitch_rad + math.atan(a)), 2),
        "roll_deg": round(-math.degrees(math.atan(b)), 2),
        "residual_m": round(fit.residual_m, 4) if fitted and fit else 0.0,
        "fitted": fitted,
        "reason": "" if fitted or fit is None else fit.reason,
    }


def evaluate(a: argparse.Namespace, depth: Depth, cam: Camera) -> dict[str, Any]:
    from services.obstacle_watch import corridor as cor
    from services.obstacle_watch.watch import ObstacleWatch, WatchParams

    p = params_of(WatchParams, "obstacle_watch", a.params)
    g = cam.g
    frame: DepthFrame = {
        "stamp_ns": 1,
        "seq": 0,
        "frame_id": "camera_depth",
        "width": g.width,
        "height": g.height,
        "fx": g.fx,
        "fy": g.fy,
        "cx": g.cx,
        "cy": g.cy,
        "depth_mm": depth.depth_mm,
        "min_range_m": g.min_range_m,
        "max_range_m": g.max_range_m,
        "mount": {"height_m": g.height_m, "forward_m": g.forward_m, "pitch_rad": g.pitch_rad},
    }
    watch = ObstacleWatch(p, calibrated=cam.mount.floor())
    step = watch.on_frame(frame, 0.0)
    xy = step.points[:, :2] if step.points is not None else np.zeros((0, 2), np.float32)
    proj = watch.band(g)
    need = watch.min_points_for(proj.pixels)
    rows, hit_any = [], np.zeros(len(xy), dtype=bool)
    for deg in a.heading_list:
        t = math.radians(deg)
        path = np.array([[0.0, 0.0], [p.range_m * math.cos(t), p.range_m * math.sin(t)]])
        corridor = cor.along_path(path, (0.0, 0.0, 0.0), 0, p.range_m, p.half_width_m)
        hit = cor.check(corridor, xy, need, p.depth_window_m)
        hit_any |= hit.mask
        rows.append(
            {
                "deg": round(deg, 3),
                "blocked": bool(hit.blocked),
                "distance_m": round(hit.distance_m, 3) if hit.blocked else None,
                "points": int(hit.points),
            }
        )
    m = cam.mount
    report = {
        "headings": rows,
        "floor": floor_report(watch, g),
        "mount": {
            "height_m": round(m.height_m, 4),
            "pitch_deg": round(m.pitch_deg, 2),
            "roll_deg": round(m.roll_deg, 2),
            "source": cam.source,
            "points": m.points,
            "residual_m": round(m.residual_m, 4),
        },
        "frame": {
            "width": g.width,
            "height": g.height,
            "intrinsics": [round(v, 2) for v in (g.fx, g.fy, g.cx, g.cy)],
        },
        "band_points": len(xy),
        "min_points": need,
    }
    if a.png is not None:
        write_overlay(a.png, depth.depth_mm, watch, proj, hit_any, p)
    return report


def write_overlay(
    out: Path,
    depth_mm: np.ndarray,
    watch: ObstacleWatch,
    band: Any,
    hits: np.ndarray,
    p: WatchParams,
) -> None:
    from evaluation.obstacle_check.overlay import draw, full_size

    g, s, shape = band.g, p.pixel_stride, depth_mm.shape
    below = projector_for(g, -0.05, watch.band_floor_m, s, watch.floor)
    band_mask = band.mask(depth_mm)
    hit_mask = np.zeros(band_mask.size, dtype=bool)
    hit_mask[np.flatnonzero(band_mask)[hits]] = True
    draw(
        depth_mm,
        full_size(below.mask(depth_mm), s, shape),
        full_size(band_mask, s, shape),
        full_size(hit_mask.reshape(band_mask.shape), s, shape),
        out,
        g.max_range_m,
    )


def text(r: dict[str, Any]) -> str:
    m, f, k = r["mount"], r["floor"], r["frame"]
    fit = f"residual {f['residual_m'] * 100:.1f} cm" if f["fitted"] else f"kept: {f['reason']}"
    seen = (
        f", {m['points']} floor points, rms {m['residual_m'] * 100:.1f} cm" if m["points"] else ""
    )
    fitted = "fitted in this frame, " if f["fitted"] else ""
    lines = [
        f"frame {k['width']}x{k['height']}, fx fy cx cy "
        + " ".join(f"{v:g}" for v in k["intrinsics"]),
        f"mount  height {m['height_m']:.3f} m, pitch {m['pitch_deg']:.1f} deg, "
        f"roll {m['roll_deg']:.1f} deg ({m['source']}{seen})",
        f"floor  height {f['height_m']:.3f} m, pitch {f['pitch_deg']:.1f} deg, "
        f"roll {f['roll_deg']:.1f} deg ({fitted}{fit})",
        f"band   {r['band_points']} points; an obstacle needs {r['min_points']}",
    ]
    for h in r["headings"]:
        what = f"blocked at {h['distance_m']:.2f} m" if h["blocked"] else "clear"
        lines.append(f"{h['deg']:7.1f} deg  {what:<20} {h['points']:6d} points")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    try:
        a = parse(sys.argv[1:] if argv is None else argv)
        depth = load_depth(a)
        cam = camera(a, depth)
        report = evaluate(a, depth, cam)
    except (BadInput, DepthFileError, NoFloor, ConfigError, ValueError, OSError) as e:
        print(f"check: {e}", file=sys.stderr)
        return 2
    try:
        print(json.dumps(report) if a.json else text(report), flush=True)
    except BrokenPipeError:  # the reader (e.g. `head`) stopped early; no error at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
