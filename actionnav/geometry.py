"""Small geometry shared by the world's modules."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) in radians wrapped to [-pi, pi]; a scalar stays a Python float, an array stays an array."""
    if np.ndim(a) == 0:
        return math.atan2(math.sin(a), math.cos(a))
    return np.arctan2(np.sin(a), np.cos(a))
