"""Monocular landmark sighting: where a named, coloured landmark is in one image, and how far.

Stage I knows only the instruction and the first image, as a real video generator does. The sim's
landmarks that instructions name by colour ("the red marker", "the green door") are painted in one
of a few saturated colours, so the named one can be found as a colour blob. Bearing comes from the
blob's column and the camera's known field of view; range from the row where the blob meets the
floor, with the embodiment's known camera height and pitch (flat-ground geometry). Both are real
monocular estimates: occlusion, a blob cut off by the image border, lighting and same-coloured
clutter all put scene-dependent error into them, which is what the loop then has to correct.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

# Paint colours of the sim's coloured landmarks (mirrors lerobot_flowdit.envs.scenes.COLOURS).
PAINT: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.12, 0.12), "green": (0.1, 0.7, 0.2), "blue": (0.12, 0.3, 0.9),
    "yellow": (0.95, 0.85, 0.1), "orange": (0.95, 0.5, 0.1), "purple": (0.55, 0.2, 0.75),
}
CHROMA_TOL = 0.09  # max distance in normalised-chromaticity space to count as the paint colour
MIN_PIXELS = 10  # smaller blobs are noise at 224 px


@dataclass(frozen=True)
class Camera:
    """Pinhole camera of an embodiment: what Stage I may know about its own robot."""

    fovy_deg: float
    height_m: float
    pitch_deg: float  # negative looks down

    def focal_px(self, size: int) -> float:
        return (size / 2.0) / math.tan(math.radians(self.fovy_deg) / 2.0)


@dataclass(frozen=True)
class Sighting:
    bearing_deg: float  # + = left of the optical axis
    range_m: float | None  # ground range to the blob's floor contact; None when it cannot be told
    area_fraction: float  # share of the image the blob covers
    bottom_row: int


def camera_for(embodiment: str, height_m: float | None = None) -> Camera:
    """The embodiment's camera from the sim's embodiment table (fallback: the documented rigs)."""
    fallback = {"g1": (75.0, 1.2, -12.0), "wheeled": (75.0, 0.4, -3.0), "drone": (85.0, 1.2, -8.0)}[embodiment]
    try:
        from lerobot_flowdit.envs.embodiments import get_embodiment

        e = get_embodiment(embodiment)
        fovy, h, pitch = e.fovy_deg, e.camera_height, e.camera_pitch_deg
    except ImportError:
        fovy, h, pitch = fallback
    return Camera(float(fovy), float(height_m if height_m is not None else h), float(pitch))


def paint_of(phrase: str) -> str | None:
    """The paint colour a landmark phrase names ("the second orange shelf" -> orange), if any."""
    for word in re.findall(r"[a-z]+", phrase.lower()):
        if word in PAINT:
            return word
    return None


def colour_mask(image: np.ndarray, colour: str) -> np.ndarray:
    """Pixels whose chromaticity matches the paint (shading changes brightness, not chromaticity)."""
    rgb = image.astype(np.float32)
    total = rgb.sum(axis=-1, keepdims=True) + 1e-3
    chroma = rgb / total
    target = np.asarray(PAINT[colour], np.float32)
    target = target / target.sum()
    close = np.linalg.norm(chroma - target, axis=-1) < CHROMA_TOL
    saturated = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 35.0
    return close & saturated & (rgb.max(axis=-1) > 40.0)


def sight(image: np.ndarray, colour: str, camera: Camera) -> Sighting | None:
    """The largest blob of `colour`, as bearing and floor range; None when it is not in view."""
    import cv2

    mask = colour_mask(image, colour).astype(np.uint8)
    if int(mask.sum()) < MIN_PIXELS:
        return None
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[k, cv2.CC_STAT_AREA] < MIN_PIXELS:
        return None
    rows, cols = np.nonzero(labels == k)
    h, w = mask.shape
    f = camera.focal_px(h)
    bearing = math.degrees(math.atan2((w - 1) / 2.0 - float(cols.mean()), f))
    bottom = int(rows.max())
    rng: float | None = None
    if bottom < h - 2:  # a blob cut off by the bottom border has no visible floor contact
        below = math.radians(-camera.pitch_deg) + math.atan2(bottom + 0.5 - h / 2.0, f)
        if below > math.radians(1.0):
            rng = camera.height_m / math.tan(below) / max(math.cos(math.radians(bearing)), 0.2)
    return Sighting(bearing_deg=bearing, range_m=rng, area_fraction=float(len(rows)) / (h * w), bottom_row=bottom)
