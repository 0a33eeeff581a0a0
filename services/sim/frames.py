"""The simulator's world frame and a built map's frame.

A map built from the simulator's raw scan has its own frame: the scan was taken under a random
rigid transform (world → scan, stored in the scan's JSON sidecar) and the map pipeline moved it
again (scan → map, `transform` in the map's meta.json). `Rigid2D.world_to_map(map_dir)` is the
composition, reduced to the plane (the floor is z = 0 in both). Evaluators use it to put the
simulator's truth in the frame in which the robot localises and takes goals.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.geometry import wrap_angle


class FrameError(ValueError):
    pass


@dataclass(frozen=True)
class Rigid2D:
    tx: float = 0.0
    ty: float = 0.0
    yaw: float = 0.0

    def apply(self, x: float, y: float, theta: float = 0.0) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (
            c * x - s * y + self.tx,
            s * x + c * y + self.ty,
            wrap_angle(theta + self.yaw),
        )

    def inverse(self) -> Rigid2D:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Rigid2D(-(c * self.tx + s * self.ty), s * self.tx - c * self.ty, -self.yaw)

    @classmethod
    def from_matrix(cls, t: np.ndarray, where: str = "transform") -> Rigid2D:
        """From a 4x4 world -> map matrix whose rotation keeps the floor horizontal."""
        t = np.asarray(t, dtype=np.float64)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise FrameError(f"{where}: need a finite 4x4 matrix, got shape {t.shape}")
        if abs(t[2, 2] - 1.0) > 1e-3:
            raise FrameError(
                f"{where}: world and map floors are not parallel (R33 = {t[2, 2]:.4f})"
            )
        return cls(float(t[0, 3]), float(t[1, 3]), math.atan2(t[1, 0], t[0, 0]))

    @classmethod
    def world_to_map(cls, map_dir: str | Path, scan_json: str | Path | None = None) -> Rigid2D:
        """From the map folder's meta.json (scan -> map) and the scan's sidecar (world -> scan):
        `scan_json`, or the sidecar of the scan meta.json names as its source."""
        map_dir = Path(map_dir)
        try:
            meta = json.loads((map_dir / "meta.json").read_text())
            m = np.asarray(meta["transform"], float)
            if scan_json is None:
                scan = Path(meta["source"]["path"])
                scan_json = scan.with_name(scan.name + ".json")
            s = np.asarray(json.loads(Path(scan_json).read_text())["transform"], float)
            t = m @ s
        except (OSError, KeyError, ValueError, TypeError) as e:
            raise FrameError(
                f"{map_dir}: cannot relate the map to the simulator's world ({e})"
            ) from None
        return cls.from_matrix(t, str(map_dir))
