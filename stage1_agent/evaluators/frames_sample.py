"""Frames shown to a model judge: evenly spaced, first and last always included."""

from __future__ import annotations

import numpy as np


def sample_frames(frames: np.ndarray, count: int) -> list[np.ndarray]:
    idx = np.unique(np.round(np.linspace(0, len(frames) - 1, max(2, count))).astype(int))
    return [frames[i] for i in idx]
