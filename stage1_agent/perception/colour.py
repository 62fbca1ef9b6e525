"""Pixels of a named paint or material, matched in a lighting-robust way (hue and relative saturation)."""

from __future__ import annotations

import re

import numpy as np

from actionnav.envs.scenes import COLOURS

# Paint colours of the sim's coloured landmarks (RGB, no alpha).
PAINT: dict[str, tuple[float, float, float]] = {name: rgba[:3] for name, rgba in COLOURS.items()}
HUE_TOL_DEG = 16.0  # max hue distance to the paint (and it must be the nearest paint hue)
MIN_SATURATION = 0.6  # HSV saturation (max-min)/max: paints ~0.75-0.9, cardboard / wood browns ~0.45-0.55 when lit
MIN_CHROMA = 50.0  # max-min in 0..255: drops dark, noisy pixels whose saturation means nothing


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


