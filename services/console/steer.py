"""The page's buttons as bus messages, with the schemas every operator's messages pass."""

from __future__ import annotations

import math
import time
from typing import Any

from common.bus import Bus, Publisher
from common.errors import MessageError
from common.messages import Goal, LocaliseGlobal, OperatorStop


class Steering:
    """The buttons of one robot's page (`robot`: the bus's own when None)."""

    def __init__(self, bus: Bus, robot: str | None = None) -> None:
        base = f"kinbot/{robot or bus.robot}"
        self.goal: Publisher[Goal] = bus.publisher(f"{base}/goal", "Goal")
        self.localise: Publisher[LocaliseGlobal] = bus.publisher(
            f"{base}/pose/global", "LocaliseGlobal"
        )
        # a person's stop: the motor gateway holds the wheels until released, whatever the
        # navigator or the obstacle watch ask (a plain pause would be undone by their resume)
        self.stop: Publisher[OperatorStop] = bus.publisher(
            f"{base}/stop", "OperatorStop", express=True
        )
        self.goals = 0
        self.sent = 0

    def handle(self, cmd: dict[str, Any]) -> str:
        """Send one command from the page; returns what was done, raises MessageError."""
        kind = cmd.get("cmd")
        now = time.time_ns()
        if kind == "goal":
            x, y = cmd.get("x"), cmd.get("y")
            if not all(isinstance(v, int | float) and math.isfinite(v) for v in (x, y)):
                raise MessageError(f"goal needs finite x and y, got {x!r}, {y!r}")
            self.goals += 1
            goal: Goal = {"stamp_ns": now, "x": float(x), "y": float(y)}  # type: ignore[arg-type]
            goal["id"] = f"console-{self.goals}"
            self.goal.put(goal)
            self.sent += 1
            return f"goal {goal['id']} at ({goal['x']:.2f}, {goal['y']:.2f})"
        if kind == "localise":
            self.localise.put({"stamp_ns": now, "reason": "console: localise again"})
            self.sent += 1
            return "localise again"
        if kind in ("pause", "resume"):
            self.stop.put({"stamp_ns": now, "hold": kind == "pause", "by": "console"})
            self.sent += 1
            return "stop held" if kind == "pause" else "stop released"
        raise MessageError(f"unknown command {kind!r}")
