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

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.scenes import COLOURS

# Paint colours of the sim's coloured landmarks (RGB, no alpha).
PAINT: dict[str, tuple[float, float, float]] = {name: rgba[:3] for name, rgba in COLOURS.items()}
HUE_TOL_DEG = 16.0  # max hue distance to the paint (and it must be the nearest paint hue)
MIN_SATURATION = 0.6  # HSV saturation (max-min)/max: paints ~0.75-0.9, cardboard / wood browns ~0.45-0.55 when lit
MIN_CHROMA = 50.0  # max-min in 0..255: drops dark, noisy pixels whose saturation means nothing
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
    """The embodiment's camera from the world's embodiment table."""
    e = get_embodiment(embodiment)
    h = height_m if height_m is not None else e.camera_height
    return Camera(float(e.fovy_deg), float(h), float(e.camera_pitch_deg))


def paint_of(phrase: str) -> str | None:
    """The paint colour a landmark phrase names ("the second orange shelf" -> orange), if any."""
    for word in re.findall(r"[a-z]+", phrase.lower()):
        if word in PAINT:
            return word
    return None


def _hue_deg(rgb: np.ndarray) -> np.ndarray:
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    d = np.maximum(mx - mn, 1e-6)
    h = np.where(mx == r, ((g - b) / d) % 6.0, np.where(mx == g, (b - r) / d + 2.0, (r - g) / d + 4.0))
    return 60.0 * h


PAINT_HUE = {name: float(_hue_deg(np.asarray(rgb, np.float64))) for name, rgb in PAINT.items()}
PAINT_SAT = {name: (max(rgb) - min(rgb)) / max(rgb) for name, rgb in PAINT.items()}


def _hue_gap(h: np.ndarray, ref: float) -> np.ndarray:
    d = np.abs(h - ref) % 360.0
    return np.minimum(d, 360.0 - d)


def colour_mask(image: np.ndarray, colour: str) -> np.ndarray:
    """Pixels of the paint `colour`, matched in a lighting-robust space: hue (unchanged by shading and by
    the grey ambient that desaturates a shadowed face) with a relative-saturation floor (value-normalised,
    so a dim face counts like a lit one) that keeps cardboard and wood browns out of orange. A pixel
    belongs to the paint whose hue is nearest, so a shadowed orange is never counted as yellow or red."""
    rgb = image.astype(np.float32)
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    sat = (mx - mn) / np.maximum(mx, 1e-3)
    hue = _hue_deg(rgb)
    own = _hue_gap(hue, PAINT_HUE[colour])
    nearest = np.min(np.stack([_hue_gap(hue, h) for h in PAINT_HUE.values()]), axis=0)
    floor = MIN_SATURATION * min(1.0, PAINT_SAT[colour] / 0.85)
    return (own <= HUE_TOL_DEG) & (own <= nearest + 1e-6) & (sat >= floor) & ((mx - mn) >= MIN_CHROMA)


# Unpainted landmarks a colour cannot name but a material can: pallets (wrapped goods on a wooden base)
# and stacks of boxes are cardboard / wood brown, duller than any paint (saturation ~0.35-0.6).
MATERIALS = ("cardboard",)
CARDBOARD_HUE = (20.0, 42.0)
CARDBOARD_SAT = (0.3, 0.66)


def material_mask(image: np.ndarray, material: str) -> np.ndarray:
    if material != "cardboard":
        raise ValueError(f"unknown material {material!r}; known: {MATERIALS}")
    rgb = image.astype(np.float32)
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    sat = (mx - mn) / np.maximum(mx, 1e-3)
    hue = _hue_deg(rgb)
    return ((hue >= CARDBOARD_HUE[0]) & (hue <= CARDBOARD_HUE[1]) & (sat >= CARDBOARD_SAT[0]) & (sat <= CARDBOARD_SAT[1])
            & ((mx - mn) >= 22.0) & (mx >= 45.0))


def target_mask(image: np.ndarray, look: str) -> np.ndarray:
    """Pixels of what the judge / grounding looks for: a paint colour name, or a material."""
    return material_mask(image, look) if look in MATERIALS else colour_mask(image, look)


def sight_all(image: np.ndarray, look: str, camera: Camera, limit: int = 4) -> list[Sighting]:
    """The blobs of `look` (paint colour or material), largest first, as bearing and floor range."""
    import cv2

    mask = target_mask(image, look).astype(np.uint8)
    if int(mask.sum()) < MIN_PIXELS:
        return []
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    order = [k for k in (1 + np.argsort(-stats[1:, cv2.CC_STAT_AREA])) if stats[k, cv2.CC_STAT_AREA] >= MIN_PIXELS]
    h, w = mask.shape
    f = camera.focal_px(h)
    out = []
    for k in order[:limit]:
        rows, cols = np.nonzero(labels == k)
        bearing = math.degrees(math.atan2((w - 1) / 2.0 - float(cols.mean()), f))
        bottom = int(rows.max())
        rng: float | None = None
        if bottom < h - 2:  # a blob cut off by the bottom border has no visible floor contact
            below = math.radians(-camera.pitch_deg) + math.atan2(bottom + 0.5 - h / 2.0, f)
            if below > math.radians(1.0):
                rng = camera.height_m / math.tan(below) / max(math.cos(math.radians(bearing)), 0.2)
        out.append(Sighting(bearing_deg=bearing, range_m=rng, area_fraction=float(len(rows)) / (h * w), bottom_row=bottom))
    return out


def sight(image: np.ndarray, look: str, camera: Camera) -> Sighting | None:
    """The largest blob of `look` (a paint colour, or a material such as cardboard), as bearing and
    floor range; None when it is not in view."""
    found = sight_all(image, look, camera, limit=1)
    return found[0] if found else None


DOOR_BEARING_MAX_DEG = 15.0  # a door named without its colour is the painted panel (nearly) straight ahead
DOOR_ASPECT_MIN = 1.2  # height / width of a door panel's bounding box


def door_colour_ahead(image: np.ndarray, camera: Camera) -> str | None:
    """The paint of the door-shaped panel closest to straight ahead ("the exit door" at a corridor's end):
    a blob of one paint, taller than wide, with its floor contact in view, within a few degrees of the
    optical axis. None when there is no such panel."""
    import cv2

    h, w = image.shape[:2]
    f = camera.focal_px(h)
    best: tuple[float, str] | None = None
    for colour in PAINT:
        mask = colour_mask(image, colour).astype(np.uint8)
        if int(mask.sum()) < 4 * MIN_PIXELS:
            continue
        n, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        for k in range(1, n):
            x, y, bw, bh, area = (int(v) for v in stats[k])
            if area < 4 * MIN_PIXELS or bh < DOOR_ASPECT_MIN * bw or y + bh >= h - 2:
                continue
            bearing = abs(math.degrees(math.atan2((w - 1) / 2.0 - float(cents[k][0]), f)))
            if bearing <= DOOR_BEARING_MAX_DEG and (best is None or bearing < best[0]):
                best = (bearing, colour)
    return None if best is None else best[1]
