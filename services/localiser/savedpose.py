"""The last converged pose on disk, so a restarted localiser resumes there (as AMCL does with its
saved pose) instead of localising globally from nothing.

`<state_dir>/localiser-<robot>.json`: the map-frame pose, the odometry pose and sequence number
of the same instant (the restarted filter adds the odometry driven since, if the odom frame is
the same), the map version and `saved_ns` (ns since the Unix epoch). Written durably with
`common.files.write_atomic`, so a kill leaves the previous or the new record, never a torn one.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from common.files import write_atomic
from common.odombuf import Pose, carry


@dataclass(frozen=True)
class SavedPose:
    pose: Pose  # map frame: x, y (m), theta (rad)
    odom: Pose | None  # odometry pose of the same instant (odom frame)
    odom_seq: int  # sequence number of that odometry sample (-1: none)
    map_version: int
    saved_ns: int

    def age_s(self) -> float:
        return max(0.0, (time.time_ns() - self.saved_ns) / 1e9)

    def now(self, odom: Pose | None, odom_seq: int, jump_m: float) -> Pose:
        """The pose carried by the odometry since it was saved: only when `odom` is in the same
        odom frame (its seq did not go back and it moved less than `jump_m` per second since;
        a restarted motor gateway counts from zero). Otherwise the saved pose as it is."""
        if self.odom is None or odom is None or odom_seq < self.odom_seq:
            return self.pose
        if math.dist(self.odom[:2], odom[:2]) > jump_m * max(1.0, self.age_s()):
            return self.pose
        return carry(self.pose, self.odom, odom)


class PoseFile:
    def __init__(self, state_dir: str, robot: str) -> None:
        self.path = Path(state_dir) / f"localiser-{robot}.json" if state_dir else None

    def save(self, saved: SavedPose) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(self.path, json.dumps(asdict(saved)).encode())

    def load(self) -> SavedPose | None:
        """The saved record, or None when there is none or it does not parse (a bad file is
        no reason not to start: the filter then localises globally)."""
        if self.path is None or not self.path.exists():
            return None
        try:
            d = json.loads(self.path.read_text())
            x, y, th = (float(v) for v in d["pose"])
            odom = None if d["odom"] is None else tuple(float(v) for v in d["odom"])
            if odom is not None and len(odom) != 3:
                return None
            rec = SavedPose(
                (x, y, th), odom, int(d["odom_seq"]), int(d["map_version"]), int(d["saved_ns"])
            )
        except (OSError, ValueError, KeyError, TypeError):
            return None
        if len(rec.pose) != 3 or (rec.odom is not None and len(rec.odom) != 3):
            return None
        if not all(math.isfinite(v) for v in (*rec.pose, *(rec.odom or ()))):
            return None
        return rec
