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
        """(B, 3) raw command -> (B, 3) command inside [-limit, limit].

        A row with any non-finite value stays all-NaN, so that `VelocityLimitProcessorStep` turns it into
        a stop *after* unnormalisation (0 in normalised units is the middle of the dataset's range, not
        zero velocity); the smoother keeps that row's last good command.
        """
        raw = action.float()
        bad = ~torch.isfinite(raw).all(dim=-1, keepdim=True)
        out = torch.nan_to_num(raw, nan=0.0, posinf=0.0, neginf=0.0)
        out[..., 2] = out[..., 2] * self.yaw_scale
        same = self._previous is not None and self._previous.shape == out.shape
        if same and self.ema_alpha > 0:
            out = self.ema_alpha * self._previous + (1.0 - self.ema_alpha) * out
        out = out.clamp(-self.limit, self.limit)
        self._previous = torch.where(bad, self._previous, out) if same else torch.where(bad, 0.0, out)
        return out.masked_fill(bad, float("nan"))
