"""The active goal on disk, so a navigator killed mid-drive resumes it when restarted.

`<state_dir>/navigator-<robot>.json` holds `{"goal": Goal, "received_ns": ns since the Unix
epoch}`; it is written durably (`common.files.write_atomic`) when a goal is taken and removed
when the goal ends or the navigator stops cleanly, so only a crash leaves it behind.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import cast

from common import schemas
from common.errors import KinbotError
from common.files import fsync_dir, write_atomic
from common.messages import Goal


class GoalFile:
    def __init__(self, state_dir: str, robot: str) -> None:
        self.path = Path(state_dir) / f"navigator-{robot}.json" if state_dir else None

    def save(self, goal: Goal, received_ns: int | None = None) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        rec = {"goal": goal, "received_ns": time.time_ns() if received_ns is None else received_ns}
        write_atomic(self.path, json.dumps(rec).encode())

    def clear(self) -> None:
        if self.path is None or not self.path.exists():
            return
        os.unlink(self.path)
        fsync_dir(self.path.parent)

    def load(self) -> tuple[Goal, float] | None:
        """The saved goal and its age in seconds; None when there is none. A file that does not
        parse or whose goal is not a valid Goal raises KinbotError (the caller logs and clears)."""
        if self.path is None or not self.path.exists():
            return None
        try:
            rec = json.loads(self.path.read_text())
            goal = dict(rec["goal"])
            age_s = (time.time_ns() - int(rec["received_ns"])) / 1e9
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise KinbotError(f"{self.path}: not a saved goal ({e})") from None
        return cast(Goal, schemas.get("Goal").validate(goal)), max(0.0, age_s)  # valid: a Goal
