"""TUM RGB-D folder driver.

Accepted layouts:
- the benchmark's: `depth/<timestamp>.png` (16-bit, value / depth_scale = metres) listed with
  their timestamps (seconds) in `depth.txt` (`# comment` lines, then `timestamp filename`);
  without `depth.txt`, the files in `depth/` are taken in name order, stamped from the name
  when it is a number of seconds;
- the bare numbered one (`1_depth.png`, `2_depth.png`, ...), stamped `start_ns + i / rate_hz`.

Depth is converted to uint16 millimetres (0 stays "no return"). Intrinsics and mount come from
the `CameraInfo` given (TUM's fr1 camera: fx 517.3, fy 516.5, cx 318.6, cy 255.3; the slambook
pair: fx 520.9, fy 521.0, cx 325.1, cy 249.7).
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import cv2
import numpy as np

from common.messages import DepthFrame
from services.depth_capture.drivers import CameraInfo, DepthDriver, DriverError

TUM_DEPTH_SCALE = 5000.0  # PNG units per metre


def seconds_to_ns(text: str) -> int:
    """'1305031102.160407' -> 1305031102160407000 exactly (a float loses the microseconds)."""
    d = Decimal(text)
    if not d.is_finite():
        raise ValueError(f"not a time: {text!r}")
    return int(d * 1_000_000_000)


class TumDriver(DepthDriver):
    name = "tum"

    def __init__(
        self,
        folder: str | os.PathLike[str],
        camera: CameraInfo | None = None,
        depth_scale: float = TUM_DEPTH_SCALE,
        rate_hz: float = 30.0,
        start_ns: int = 0,
        loop: bool = False,
        pace: bool = False,
    ) -> None:
        self.folder = Path(folder)
        self.camera = camera or CameraInfo()
        if depth_scale <= 0 or rate_hz <= 0:
            raise DriverError(f"{self.folder}: depth_scale and rate_hz must be > 0")
        self.depth_scale = depth_scale
        self.rate_hz = rate_hz
        self.start_ns = start_ns
        self.loop = loop
        self.pace = pace  # sleep so frames come out at their stamps' spacing
        if not self.folder.is_dir():
            raise DriverError(
                f"{self.folder}: no such folder (expected TUM RGB-D layout: "
                "depth/*.png with depth.txt, or N_depth.png files)"
            )
        self.index = self._index()
        if not self.index:
            raise DriverError(f"{self.folder}: no depth images (depth/*.png or N_depth.png)")

    def _index(self) -> list[tuple[int, Path]]:
        listing = self.folder / "depth.txt"
        if listing.is_file():
            out = []
            for n, line in enumerate(listing.read_text().splitlines(), 1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                parts = line.split()
                try:
                    stamp_ns = seconds_to_ns(parts[0])
                    out.append((stamp_ns, self.folder / parts[1]))
                except (ValueError, IndexError, ArithmeticError):
                    raise DriverError(
                        f"{listing}:{n}: expected 'timestamp filename', got {line!r}"
                    ) from None
            return out
        period_ns = round(1e9 / self.rate_hz)
        sub = self.folder / "depth"
        if sub.is_dir():
            files = sorted(sub.glob("*.png"))
            out = []
            for i, f in enumerate(files):
                try:
                    stamp_ns = seconds_to_ns(f.stem)
                except (ValueError, ArithmeticError):
                    stamp_ns = self.start_ns + i * period_ns
                out.append((stamp_ns, f))
            return out
        numbered = []
        for f in self.folder.glob("*_depth.png"):
            m = re.fullmatch(r"(\d+)_depth", f.stem)
            if m:
                numbered.append((int(m.group(1)), f))
        numbered.sort()
        return [(self.start_ns + i * period_ns, f) for i, (_, f) in enumerate(numbered)]

    def read_mm(self, path: Path) -> np.ndarray:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise DriverError(f"{path}: missing or not an image")
        if img.dtype != np.uint16 or img.ndim != 2:
            raise DriverError(
                f"{path}: expected a 16-bit single-channel depth PNG, got "
                f"{img.dtype} with shape {img.shape}"
            )
        mm = np.rint(img.astype(np.float32) * np.float32(1000.0 / self.depth_scale))
        return np.clip(mm, 0, 65535).astype(np.uint16)

    def frames(self) -> Iterator[DepthFrame]:
        seq = 0
        span_ns = self.index[-1][0] - self.index[0][0] + round(1e9 / self.rate_hz)
        t0_wall = time.monotonic_ns()
        t0_stamp = self.index[0][0]
        lap = 0
        while True:
            for stamp_ns, path in self.index:
                stamp = stamp_ns + lap * span_ns
                if self.pace:
                    wait_ns = (stamp - t0_stamp) - (time.monotonic_ns() - t0_wall)
                    if wait_ns > 0:
                        time.sleep(wait_ns / 1e9)
                yield self.camera.make_frame(self.read_mm(path), stamp, seq)
                seq += 1
            if not self.loop:
                return
            lap += 1
