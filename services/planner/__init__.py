"""Path planner: A* with a clearance cost on the navigable grid, then a line-of-sight smoother."""

from .errors import (
    GoalOccupied,
    NoPath,
    OutOfMap,
    PlanError,
    SmoothingViolation,
    StartOccupied,
)
from .planner import PlanOptions, PlanResult, clearance_cost, error_dict, plan, prepare, warm_up

__all__ = [
    "GoalOccupied",
    "NoPath",
    "OutOfMap",
    "PlanError",
    "PlanOptions",
    "PlanResult",
    "SmoothingViolation",
    "StartOccupied",
    "clearance_cost",
    "error_dict",
    "plan",
    "prepare",
    "warm_up",
]
