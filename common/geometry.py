"""Plane geometry shared by the services: angles in radians."""

from __future__ import annotations

import math
from typing import overload

import numpy as np


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: np.ndarray) -> np.ndarray: ...
def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) in rad wrapped to [-pi, pi); an array is wrapped element-wise."""
    return (a + math.pi) % math.tau - math.pi
