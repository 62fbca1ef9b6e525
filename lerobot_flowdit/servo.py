"""Heading servo for closed loop: the horizontal offset between the live view and the reference view.

Teach-and-repeat navigation steers by the sideways displacement of the scene between the current image
and the taught image of the same place: a robot yawed right of the taught heading sees the scene
shifted left, and turning until the offset vanishes brings it back onto the route. Here the taught
image is the reference frame at the tracked progress; the offset is found by correlating the middle
band of the two (grey, local-contrast normalised) images over a range of horizontal shifts.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from lerobot_flowdit.encoders import grey, local_contrast

BAND_WIDTH = 64
BAND_HEIGHT = 24


def image_band(frames: Tensor) -> Tensor:
    """(..., 3, H, W) -> (..., BAND_HEIGHT, BAND_WIDTH): the image's middle rows, grey, contrast-normalised."""
    gray = grey(frames)
    h = gray.shape[-2]
    middle = gray[..., int(0.3 * h) : max(int(0.7 * h), int(0.3 * h) + 1), :]
    small = local_contrast(F.interpolate(middle, size=(BAND_HEIGHT, BAND_WIDTH), mode="area"))
    return small.reshape(*frames.shape[:-3], BAND_HEIGHT, BAND_WIDTH)


def horizontal_offset(live: Tensor, ref: Tensor, max_shift: float = 0.25, min_peak: float = 0.5) -> Tensor:
    """(B, h, w) bands -> (B,) where the reference's scene sits relative to the live one, in image widths.

    Positive: the reference shows the scene further right, i.e. the reference camera is yawed left of
    the robot (turn left, positive omega, to align). The score of a shift is the normalised
    cross-correlation of the overlapping columns; 0 is returned where the best score is below
    `min_peak` (textureless views, or a view that does not match at all), so the servo never acts on noise.
    """
    w = live.shape[-1]
    m = max(1, round(max_shift * w))
    shifts = torch.arange(-m, m + 1, device=live.device)
    scores = []
    for s in shifts.tolist():  # live column x against reference column x + s
        a = live[..., max(0, -s) : w - max(0, s)]
        b = ref[..., max(0, s) : w - max(0, -s)]
        num = (a * b).sum(dim=(-2, -1))
        scores.append(num / ((a * a).sum(dim=(-2, -1)) * (b * b).sum(dim=(-2, -1))).sqrt().clamp_min(1e-6))
    scores = torch.stack(scores, dim=-1)  # (B, 2m+1)
    best, k = scores.max(dim=-1)
    offset = shifts[k].float()
    # sub-pixel refinement: the parabola through the peak and its neighbours
    inner = (k > 0) & (k < len(shifts) - 1)
    left = scores.gather(-1, (k - 1).clamp_min(0)[..., None])[..., 0]
    right = scores.gather(-1, (k + 1).clamp_max(len(shifts) - 1)[..., None])[..., 0]
    denom = left - 2 * best + right
    frac = torch.where(inner & (denom < 0), 0.5 * (left - right) / denom.where(denom < 0, -1.0), 0.0)
    offset = (offset + frac) / w
    return torch.where(best >= min_peak, offset, torch.zeros_like(offset))
