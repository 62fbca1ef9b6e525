"""Post-processing of executed velocity commands: EMA smoothing, yaw scaling, clamping (paper IV-E)."""

from __future__ import annotations

import torch
from torch import Tensor


class VelocityPostProcess:
    """Stateful per-episode smoother applied to each executed command in normalised units.

    It lives in the policy rather than in LeRobot's postprocessor pipeline because its state must be
    cleared on `policy.reset()`; the pipeline is not reset between episodes.
    """

    def __init__(self, ema_alpha: float, yaw_scale: float, limit: float) -> None:
        self.ema_alpha = ema_alpha
        self.yaw_scale = yaw_scale
        self.limit = limit
        self._previous: Tensor | None = None

    def reset(self) -> None:
        self._previous = None

    def __call__(self, action: Tensor) -> Tensor:
        """(B, 3) raw command -> (B, 3) finite command inside [-limit, limit]."""
        out = torch.nan_to_num(action.float(), nan=0.0, posinf=0.0, neginf=0.0)
        out[..., 2] = out[..., 2] * self.yaw_scale
        if self._previous is not None and self.ema_alpha > 0 and self._previous.shape == out.shape:
            out = self.ema_alpha * self._previous + (1.0 - self.ema_alpha) * out
        out = out.clamp(-self.limit, self.limit)
        self._previous = out
        return out
