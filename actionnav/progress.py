"""Where along a reference video a live view is: thumbnail place descriptors and a forward-only tracker.

Shared by FlowDiT's closed loop (`progress_features=thumbnail`) and the nav envs, which align the reference
cameras they give other policies by the same tracker (`--env.reference_alignment=thumbnail`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor


def local_contrast(gray: Tensor, k: int = 5) -> Tensor:
    """Subtract the local mean and divide by the local std, so matching scores do not depend on lighting."""
    mean = F.avg_pool2d(gray, k, stride=1, padding=k // 2, count_include_pad=False)
    var = F.avg_pool2d((gray - mean) ** 2, k, stride=1, padding=k // 2, count_include_pad=False)
    return (gray - mean) / (var + 1e-3).sqrt()


def grey(frames: Tensor) -> Tensor:
    """(..., 3, H, W) -> (N, 1, H, W) channel mean, leading dimensions flattened."""
    return frames.reshape(-1, *frames.shape[-3:]).float().mean(dim=1, keepdim=True)


def thumbnail_descriptor(frames: Tensor, size: int = 32) -> Tensor:
    """(..., 3, H, W) -> (..., size*size) unit-norm, patch-normalised grey thumbnails (SeqSLAM-style).

    A place descriptor for following a route: insensitive to lighting and to small misalignments,
    and informative without any learned weights, unlike the features of an untrained backbone.
    """
    small = local_contrast(F.interpolate(grey(frames), size=(size, size), mode="area")).flatten(1)
    return F.normalize(small, dim=-1).reshape(*frames.shape[:-3], -1)


def track_progress(position: Tensor, ref_desc: Tensor, live_desc: Tensor, length: Tensor,
                   search: int, prior: float) -> Tensor:
    """Next reference index (B,) the live view matches, searching `search` frames forward from `position`.

    Scores are cosine similarities of the descriptors (ref (B, T, D), live (B, D)) minus `prior` per
    frame of departure from advancing one frame per step, so that noisy similarities cannot race
    ahead; the robot may also stand still (offset 0). Never moves backwards and never past `length - 1`.
    """
    span = torch.arange(search + 1, device=position.device)
    cand = torch.minimum(position[:, None] + span[None], (length - 1)[:, None])  # (B, S)
    rows = torch.arange(cand.shape[0], device=position.device)[:, None]
    sims = F.cosine_similarity(ref_desc[rows, cand], live_desc[:, None], dim=-1)  # (B, S)
    sims = sims - prior * (span[None] - 1).abs()
    return cand[rows[:, 0], sims.argmax(dim=1)]
