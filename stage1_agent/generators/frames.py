"""Each video pipeline's shape rules, so a request is normalised before it reaches the model.

Wan's VAE compresses time 4x (frame count 4k+1) and LTX's 8x (8k+1); spatial sizes must be
multiples of the VAE stride times the transformer patch (16 for Wan 2.1/A14B, 32 for the Wan 2.2 5B
TI2V VAE and for LTX). Rounding here avoids silent resizes or shape errors deep inside a pipeline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FrameRule:
    temporal: int  # frame count must be temporal * k + 1
    spatial: int  # height and width must be multiples of this
    min_frames: int = 9


WAN_TI2V_5B = FrameRule(temporal=4, spatial=32)
WAN_A14B = FrameRule(temporal=4, spatial=16)
LTX = FrameRule(temporal=8, spatial=32)


def normalise_frames(num_frames: int, rule: FrameRule) -> int:
    """Nearest valid count (ties round up), never below the rule's minimum."""
    k = max(0, int(np.floor((max(num_frames, 1) - 1) / rule.temporal + 0.5)))
    return max(rule.temporal * k + 1, rule.min_frames if (rule.min_frames - 1) % rule.temporal == 0 else rule.temporal + 1)


def normalise_size(height: int, width: int, rule: FrameRule) -> tuple[int, int]:
    """Round each side to the nearest multiple of the spatial stride (at least one stride)."""
    def snap(x: int) -> int:
        return max(rule.spatial, int(round(x / rule.spatial)) * rule.spatial)
    return snap(height), snap(width)


def fit_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Resize + centre-crop to (height, width) without distorting the aspect ratio."""
    import cv2

    h, w = image.shape[:2]
    scale = max(height / h, width / w)
    nh, nw = max(height, int(round(h * scale))), max(width, int(round(w * scale)))
    resized = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    y0, x0 = (nh - height) // 2, (nw - width) // 2
    return np.ascontiguousarray(resized[y0:y0 + height, x0:x0 + width])


def to_uint8_frames(video: object) -> np.ndarray:
    """A pipeline's `frames` output (np float 0..1, torch, or PIL list; batch of 1) -> (T, H, W, 3) uint8."""
    if isinstance(video, (list, tuple)) and video and isinstance(video[0], (list, tuple)):
        video = video[0]
    if isinstance(video, (list, tuple)):
        arr = np.stack([np.asarray(f) for f in video])
    else:
        arr = np.asarray(video.detach().cpu().float().numpy() if hasattr(video, "detach") else video)
        if arr.ndim == 5:
            arr = arr[0]
    if arr.dtype != np.uint8:
        arr = np.clip(np.round(arr.astype(np.float32) * 255.0), 0, 255).astype(np.uint8)
    return arr
