"""What the robot did around each fault of a mission, read from the recording's truth track.

    effects = fault_effects(load(mcap), [("planner", t_kill_s), ...])

For each fault (node name, wall time in s): whether the robot was moving, when it came to rest
after the fault (if it did), and how long it stood before it drove on (the gap). Speeds come from
the simulator's truth (kinbot/sim/<robot>/truth), so the figures do not depend on any service.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.geometry import wrap_angle
from evaluation.demo.score import Recording

MOVING_M_S = 0.02  # faster than this counts as moving
TURNING_RAD_S = 0.1  # or turning faster than this
WINDOW_S = 0.2  # speed over this window of truth samples


@dataclass
class FaultEffect:
    node: str
    at_s: float  # seconds since the goal
    moving: bool  # the robot was moving when the node died
    rest_after_s: float | None  # from the fault to the robot at rest (None: it never stopped)
    gap_s: float  # how long it stood still between the fault and driving on (0 if it never stopped)
    drove_on: bool  # it moved again after the fault
    ready_again_s: float | None = None  # from the fault to the node ready again (launcher's view)

    def line(self) -> str:
        ready = f"{self.ready_again_s:.1f} s" if self.ready_again_s is not None else "never"
        if not self.moving:
            did = "was standing"
        elif self.rest_after_s is None:
            did = "kept driving"
        else:
            did = f"stopped in {self.rest_after_s:.2f} s"
        on = f"stood {self.gap_s:.1f} s, drove on" if self.drove_on else "did not drive on"
        return f"{self.node:<15} at {self.at_s:6.1f} s: {did}; {on}; ready again after {ready}"


def speeds(rec: Recording) -> list[tuple[float, float]]:
    """(time s, motion) over the truth track: speed in m/s, or a turn in place as its
    equivalent (MOVING_M_S at TURNING_RAD_S), whichever is larger."""
    tr = [(t, float(m["x"]), float(m["y"]), float(m["theta"])) for t, m in rec.truth]
    out, j = [], 0
    for i, (t, x, y, th) in enumerate(tr):
        while tr[j][0] < t - WINDOW_S:
            j += 1
        if i > j:
            t0, x0, y0, th0 = tr[j]
            v = math.hypot(x - x0, y - y0) / (t - t0)
            w = abs(wrap_angle(th - th0)) / (t - t0)
            out.append((t, max(v, w * MOVING_M_S / TURNING_RAD_S)))
    return out


def fault_effects(
    rec: Recording, faults: list[tuple[str, float]], t_goal: float
) -> list[FaultEffect]:
    sp = speeds(rec)
    effects = []
    for node, t_f in faults:
        before = [v for t, v in sp if t_f - WINDOW_S <= t <= t_f]
        moving = bool(before) and max(before) > MOVING_M_S
        after = [(t, v) for t, v in sp if t > t_f]
        rest = next((t for t, v in after if v <= MOVING_M_S), None)
        drive = next(
            (t for t, v in after if rest is not None and t > rest and v > MOVING_M_S), None
        )
        effects.append(
            FaultEffect(
                node=node,
                at_s=t_f - t_goal,
                moving=moving,
                rest_after_s=(rest - t_f) if (moving and rest is not None) else None,
                gap_s=(drive - rest) if (rest is not None and drive is not None) else 0.0,
                drove_on=drive is not None or (moving and rest is None),
            )
        )
    return effects
