"""Monocular landmark sighting from pixels alone: where a named, coloured landmark is in one image, and how far.

The sim's landmarks that instructions name by colour are painted in one of a few saturated colours, so
the named one can be found as a colour blob. Bearing comes from the blob's column and the camera's
known field of view; range from the row where the blob meets the floor, with the embodiment's known
camera height and pitch (flat-ground geometry). This is what a judge can read from a generated clip,
which has no depth; I_0, which has the head camera's depth, is read by `instances`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stage1_agent.perception.camera import Camera
from stage1_agent.perception.colour import PAINT, colour_mask, target_mask

MIN_PIXELS = 10  # smaller blobs are noise at 224 px


@dataclass(frozen=True)
class Sighting:
    bearing_deg: float  # + = left of the optical axis
    range_m: float | None  # ground range to the blob's floor contact; None when it cannot be told
    area_fraction: float  # share of the image the blob covers
    bottom_row: int
    top_row: int = 0
    # (bearing_deg, range_m) of the blob's lowest pixel in each of its columns that shows a floor contact:
    # the footprint of the face it paints, for a planner to keep clear of
    contacts: tuple[tuple[float, float], ...] = ()


# What a blob's rows say about its kind without depth: a floor pad lies wholly below the horizon (it is lower
# than the camera); a door frame or a rack rises above it (taller than the camera is high).
FLOOR_KINDS, TALL_KINDS = ("marker",), ("door", "shelf")
HORIZON_MARGIN_PX = 2
# Cardboard that stands on the floor (a pallet's goods, a stack of boxes) tops out under this height when its
# floor contact is taken as real; goods on a rack's upper decks meet a deck, not the floor, so the same
# geometry puts their top far higher (about 3 m for the 0.9 m deck).
LOW_KINDS, LOW_TOP_MAX_M = ("pallet", "box"), 2.0


def horizon_row(camera: Camera, size: int) -> float:
    """Image row of the horizon (rays level with the floor) for a square image of `size` px."""
    return size / 2.0 - camera.focal_px(size) * math.tan(math.radians(-camera.pitch_deg))


def shape_fits(s: Sighting, kind: str | None, camera: Camera, size: int) -> bool:
    """Whether a blob's rows fit the kind the words name (any blob fits a kind with no shape rule)."""
    if kind in FLOOR_KINDS:
        return s.top_row > horizon_row(camera, size) + HORIZON_MARGIN_PX
    if kind in TALL_KINDS:
        return s.top_row < horizon_row(camera, size) - HORIZON_MARGIN_PX
    if kind in LOW_KINDS and s.range_m is not None:
        return top_height(s, camera, size) <= LOW_TOP_MAX_M
    return True


def top_height(s: Sighting, camera: Camera, size: int) -> float:
    """Height (m) of a blob's top row above the floor, with its bottom row taken as its floor contact."""
    f = camera.focal_px(size)
    below = [math.radians(-camera.pitch_deg) + math.atan2(row + 0.5 - size / 2.0, f) for row in (s.bottom_row, s.top_row)]
    ahead = camera.height_m / math.tan(max(below[0], math.radians(1.0)))
    return camera.height_m - ahead * math.tan(below[1])


def sight_all(image: np.ndarray, look: str, camera: Camera, limit: int = 4, kind: str | None = None) -> list[Sighting]:
    """The blobs of `look` (paint colour or material), largest first, as bearing and floor range; with `kind`,
    only blobs whose shape fits it (`shape_fits`)."""
    import cv2

    mask = target_mask(image, look).astype(np.uint8)
    if int(mask.sum()) < MIN_PIXELS:
        return []
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    order = [k for k in (1 + np.argsort(-stats[1:, cv2.CC_STAT_AREA])) if stats[k, cv2.CC_STAT_AREA] >= MIN_PIXELS]
    h, w = mask.shape
    f = camera.focal_px(h)
    out: list[Sighting] = []
    for k in order:
        if len(out) >= limit:
            break
        rows, cols = np.nonzero(labels == k)
        bearing = math.degrees(math.atan2((w - 1) / 2.0 - float(cols.mean()), f))
        bottom = int(rows.max())
        rng = None if bottom >= h - 2 else _floor_range(bottom, bearing, camera, f, h)  # cut off: no floor contact
        found = Sighting(bearing_deg=bearing, range_m=rng, area_fraction=float(len(rows)) / (h * w), bottom_row=bottom,
                         top_row=int(rows.min()), contacts=_contacts(rows, cols, camera, f, h, w))
        if shape_fits(found, kind, camera, h):
            out.append(found)
    return out


def _contacts(rows: np.ndarray, cols: np.ndarray, camera: Camera, f: float, h: int, w: int) -> tuple[tuple[float, float], ...]:
    """(bearing_deg, range_m) of a blob's lowest pixel in each of its columns, where that pixel is not on the
    bottom border and lies below the horizon (the same flat-ground geometry as `_floor_range`, one column each)."""
    lowest = np.full(w, -1)
    np.maximum.at(lowest, cols, rows)
    col = np.nonzero((lowest >= 0) & (lowest < h - 2))[0]
    bearing = np.degrees(np.arctan2((w - 1) / 2.0 - col, f))
    below = math.radians(-camera.pitch_deg) + np.arctan2(lowest[col] + 0.5 - h / 2.0, f)
    ok = below > math.radians(1.0)
    rng = camera.height_m / np.tan(below[ok]) / np.maximum(np.cos(np.radians(bearing[ok])), 0.2)
    return tuple((round(float(b), 2), round(float(r), 3)) for b, r in zip(bearing[ok], rng, strict=True))


def _floor_range(row: int, bearing_deg: float, camera: Camera, f: float, h: int) -> float | None:
    """Ground range to where a pixel row meets the floor (flat ground, known camera height and pitch), None at
    or above the horizon."""
    below = math.radians(-camera.pitch_deg) + math.atan2(row + 0.5 - h / 2.0, f)
    if below <= math.radians(1.0):
        return None
    return camera.height_m / math.tan(below) / max(math.cos(math.radians(bearing_deg)), 0.2)


def sight(image: np.ndarray, look: str, camera: Camera, kind: str | None = None) -> Sighting | None:
    """The largest blob of `look` (a paint colour, or a material such as cardboard) that fits `kind`, as
    bearing and floor range; None when it is not in view."""
    found = sight_all(image, look, camera, limit=1, kind=kind)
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
