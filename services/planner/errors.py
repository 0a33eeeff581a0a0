"""Planner errors: one exception type per failure, each carrying the code the Path message uses.

    PlanError (code, message)
    ├── StartOccupied       START_OCCUPIED   start not navigable (and no navigable cell within
    │                                        the snap tolerance)
    ├── GoalOccupied        GOAL_OCCUPIED    the same for the goal
    ├── OutOfMap            OUT_OF_MAP       start or goal outside the grid
    ├── NoPath              NO_PATH          start and goal not connected through navigable cells
    └── SmoothingViolation  SMOOTHING_VIOLATION  an optional smoother (gradient descent) moved the
                                             path onto non-navigable cells; the raw path and the
                                             rejected one are kept for inspection

Only the service maps these to the Path message's `status` and `message`.
"""

from __future__ import annotations

from typing import Any, Final

from common.messages import PathStatus

START_OCCUPIED: Final = "START_OCCUPIED"
GOAL_OCCUPIED: Final = "GOAL_OCCUPIED"
OUT_OF_MAP: Final = "OUT_OF_MAP"
NO_PATH: Final = "NO_PATH"
SMOOTHING_VIOLATION: Final = "SMOOTHING_VIOLATION"


class PlanError(Exception):
    """A plan that cannot be made; `code` is the Path status, `message` says why for a person."""

    code: PathStatus = "PLAN_ERROR"

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"


class StartOccupied(PlanError):
    code = START_OCCUPIED


class GoalOccupied(PlanError):
    code = GOAL_OCCUPIED


class OutOfMap(PlanError):
    code = OUT_OF_MAP


class NoPath(PlanError):
    code = NO_PATH


class SmoothingViolation(PlanError):
    """The smoothed path touches non-navigable cells.

    `bad_cells` lists (ix, iy) of the touched non-navigable cells, `rejected_xy` the smoothed
    path that was refused and `raw` the valid unsmoothed PlanResult it came from.
    """

    code = SMOOTHING_VIOLATION

    def __init__(
        self,
        message: str,
        bad_cells: list[tuple[int, int]],
        rejected_xy: list[list[float]],
        raw: Any,
    ) -> None:
        super().__init__(message)
        self.bad_cells = bad_cells
        self.rejected_xy = rejected_xy
        self.raw = raw
