"""Which reference frame an env shows as "now": the clock, or a tracker on the live camera's pixels.

A policy that reads reference frames as cameras (LeRobot's own, say) gets them at a progress index. The
clock (the step count) drifts from the robot as soon as it runs at another pace than the reference; the
thumbnail tracker finds the index from the live frame alone, as FlowDiT's closed loop does with
`progress_features=thumbnail` (actionnav.progress), so it reads no simulator state.
"""

from __future__ import annotations

import numpy as np
import torch

from actionnav.progress import thumbnail_descriptor, track_progress

ALIGNMENTS = ("clock", "thumbnail")
SEARCH, PRIOR = 6, 0.02  # FlowDiT's progress_search / progress_prior defaults


def _descriptors(frames: np.ndarray) -> torch.Tensor:
    """(T, H, W, 3) uint8 -> (T, D) place descriptors."""
    x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float() / 255.0
    return thumbnail_descriptor(x)


class ReferenceProgress:
    """Index into a reference of `length` real frames, updated once per control step."""

    def __init__(self, alignment: str, video: np.ndarray, length: int) -> None:
        if alignment not in ALIGNMENTS:
            raise ValueError(f"reference_alignment={alignment!r}: choose one of {ALIGNMENTS}")
        self.alignment, self.length = alignment, int(length)
        self._desc = _descriptors(video[: self.length]) if alignment == "thumbnail" else None
        self.index = 0

    def reset(self) -> int:
        self.index = 0
        return self.index

    def update(self, step: int, live: np.ndarray) -> int:
        """The index for control step `step`, whose live frame is `live` (H, W, 3) uint8."""
        if self._desc is None:
            self.index = min(step, self.length - 1)
        else:
            live_desc = _descriptors(live[None])
            moved = track_progress(torch.tensor([self.index]), self._desc[None], live_desc,
                                   torch.tensor([self.length]), SEARCH, PRIOR)
            self.index = int(moved[0])
        return self.index
