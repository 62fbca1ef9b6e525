"""Landmark instances in I_0 from its RGB and the head camera's depth: what the words name, and where it stands.

The instruction names a landmark by kind, paint and ordinal ("the second blue shelf", "the nearest red
marker"). Paint alone is ambiguous (a red door jamb and a red floor pad share it), so each paint blob is
lifted into 3-D with the depth camera and told apart by shape: a marker is a pad on the floor, a door a
tall frame or panel reaching above a rack's height, a shelf a row of same-paint uprights. Unpainted things
(a chair, a table, a pallet, the end of a corridor) are found as what depth shows along the way ahead.
Every position is in the robot's start frame (x forward, y left); nothing here knows where the robot is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from stage1_agent.perception.colour import target_mask

MIN_PIXELS = 12  # smaller blobs are noise at 224 px
FLOOR_TOP_M = 0.06  # a blob no higher than this lies on the floor (a painted pad)
DOOR_TOP_M = 2.6  # a door frame's lintel reaches above a rack's 2.4 m uprights
RACK_SPACING_M = 3.4  # uprights of one rack stand at most this far apart ...
RACK_GAP_M = 1.2  # ... with decks, goods and back panel between them: a stretch this long with no structure
# along the row is the floor between two racks of one row
OBSTACLE_Z_M = 0.08  # depth points higher than this are obstacles (up to what the robot's body can hit)
UPPER_Z_M = 2.15  # above a door leaf (2.0 m) and its jambs: a door frame's lintel is where the doorway is
LOW_TOP_M = 1.7  # furniture (chairs, tables, beds, carts, pallets, box stacks) stays below this; walls, racks do not
MAX_RANGE_M = 15.0
FOOTPRINT_POINTS = 200  # how many of an instance's points its footprint keeps


@dataclass(frozen=True)
class Instance:
    """One landmark seen in I_0: its paint (or material), its kind by shape, and its footprint."""

    look: str
    kind: str  # marker | door | shelf | object
    centre: tuple[float, float]  # (forward, left) m of the footprint's middle
    near_m: float  # ground distance to its nearest seen point
    width_m: float  # extent across the line of sight
    top_m: float  # highest seen point above the floor
    pixels: int
    parts: int = 1  # image blobs merged into it (a rack's uprights)
    upper: tuple[float, float] | None = None  # footprint middle of its parts above head height (a door's lintel)
    upper_span_m: float = 0.0  # how long that footprint is (a whole lintel spans its doorway, 1.2 m and more)
    footprint: tuple[tuple[float, float], ...] = ()  # a sample of its points on the floor, at every height

    @property
    def bearing_deg(self) -> float:
        return math.degrees(math.atan2(self.centre[1], self.centre[0]))

    @property
    def range_m(self) -> float:
        return float(math.hypot(*self.centre))


def _classify(top: float, parts: int, spread: float) -> str:
    if top <= FLOOR_TOP_M:
        return "marker"
    if top >= DOOR_TOP_M:
        return "door"
    if parts >= 2 and spread >= 1.2:
        return "shelf"
    return "object"


def _summarise(look: str, pts: np.ndarray, pixels: int, parts: int, solid: np.ndarray | None = None) -> Instance:
    """(N, 3) points of one landmark -> its footprint summary; given `solid` (every obstacle point in view), a
    rack's middle is that of the whole row of structure its uprights stand in (`row_extent`)."""
    xy = pts[:, :2]
    lo, hi = np.percentile(xy, 2, axis=0), np.percentile(xy, 98, axis=0)
    centre = 0.5 * (lo + hi)  # the footprint's middle: the near face is sampled far denser than the far one
    ahead = centre / max(float(np.linalg.norm(centre)), 1e-6)
    across = np.array([-ahead[1], ahead[0]])
    lateral = xy @ across
    width = float(np.percentile(lateral, 98) - np.percentile(lateral, 2))
    spread = float(np.linalg.norm(hi - lo))
    top = float(np.percentile(pts[:, 2], 99))
    high = xy[pts[:, 2] > UPPER_Z_M]
    upper, span = None, 0.0
    if len(high) >= MIN_PIXELS:
        h_lo, h_hi = np.percentile(high, 2, axis=0), np.percentile(high, 98, axis=0)
        u = 0.5 * (h_lo + h_hi)
        upper, span = (float(u[0]), float(u[1])), float(np.linalg.norm(h_hi - h_lo))
    kind = _classify(top, parts, spread)
    if kind == "shelf" and solid is not None:
        ends = row_extent(xy, solid)
        if ends is not None:
            centre = 0.5 * (ends[0] + ends[1])
    sample = xy[:: max(1, len(xy) // FOOTPRINT_POINTS)]
    return Instance(look, kind, (float(centre[0]), float(centre[1])),
                    float(np.min(np.linalg.norm(xy, axis=1))), width, top, pixels, parts, upper, span,
                    tuple((round(float(x), 2), round(float(y), 2)) for x, y in sample))


def find_instances(image: np.ndarray, points: np.ndarray, look: str) -> list[Instance]:
    """Every instance of paint or material `look` in I_0, nearest first. `points`: (H, W, 3) from `lift`.

    Blobs of the same paint that both stand tall, lie within a rack's upright spacing and have rack between
    them (depth points all along the line joining them) are one rack; every other blob is its own instance."""
    mask = target_mask(image, look) & np.isfinite(points[..., 0]) & (np.linalg.norm(points[..., :2], axis=-1) < MAX_RANGE_M)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    blobs = [points[labels == k] for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= MIN_PIXELS]
    if not blobs:
        return []
    tall = [float(np.percentile(b[:, 2], 99)) > 1.0 for b in blobs]
    solid = obstacle_points(points, 3.0)
    group = list(range(len(blobs)))

    def root(i: int) -> int:
        while group[i] != i:
            i = group[i]
        return i

    for i in range(len(blobs)):
        for j in range(i + 1, len(blobs)):
            if tall[i] and tall[j] and _footprint_gap(blobs[i], blobs[j]) <= RACK_SPACING_M:
                group[root(j)] = root(i)
    merged: dict[int, list[int]] = {}
    for i in range(len(blobs)):
        merged.setdefault(root(i), []).append(i)
    out = []
    for idx in merged.values():
        pts = np.concatenate([blobs[i] for i in idx])
        if not any(tall[i] for i in idx):
            out.append(_summarise(look, pts, len(pts), len(idx)))
            continue
        # A row of tall blobs (one image blob can hold several uprights, even of two racks seen along an aisle)
        # is cut where its structure breaks; a piece of a row counts as a row of uprights.
        pieces = _split_at_gaps(pts, solid)
        out += [_summarise(look, piece, len(piece), len(idx) if len(pieces) == 1 else max(2, len(idx)), solid)
                for piece in pieces]
    return sorted(out, key=lambda inst: inst.near_m)


def _footprint_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest ground distance between two point sets (subsampled)."""
    sa, sb = a[:: max(1, len(a) // 200), :2], b[:: max(1, len(b) // 200), :2]
    return float(np.min(np.linalg.norm(sa[:, None] - sb[None], axis=-1)))


def _split_at_gaps(pts: np.ndarray, solid: np.ndarray) -> list[np.ndarray]:
    """One paint's tall blobs (a row of racks) cut where no structure at all runs along the row for
    RACK_GAP_M or more: the floor between two racks of one row shows there, and each side is its own rack."""
    xy = pts[:, :2]
    if len(xy) < 3:
        return [pts]
    _, _, t, along = _row_frame(xy, solid)
    along = along[(along >= t.min() - 0.1) & (along <= t.max() + 0.1)]
    if len(along) < 2:
        return [pts]
    gaps = np.flatnonzero(np.diff(along) > RACK_GAP_M)
    cuts = [0.5 * (along[g] + along[g + 1]) for g in gaps]
    edges = [-np.inf, *cuts, np.inf]
    pieces = [pts[(t > lo) & (t <= hi)] for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    return [p for p in pieces if len(p) >= MIN_PIXELS] or [pts]


ROW_BAND_M = 0.7  # structure this close to a row's line (a rack is 1 m deep) belongs to the row


def _row_frame(xy: np.ndarray, solid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(centre, direction, the points' positions along the row, the sorted positions of the structure in its band)."""
    c = xy.mean(axis=0)
    u = np.linalg.svd(xy - c, full_matrices=False)[2][0]  # the row's direction
    off = np.abs((solid - c) @ np.array([-u[1], u[0]]))
    return c, u, (xy - c) @ u, np.sort((solid - c)[off < ROW_BAND_M] @ u)


def row_extent(xy: np.ndarray, solid: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The two ends (start frame) of the row of structure a rack's painted uprights `xy` stand in: from the
    uprights outward along the row for as long as depth shows structure (decks, goods, back panel) without a
    RACK_GAP_M break. The uprights nearest the robot hide the far ones of a rack seen along its length, but
    its face shows to its end; None for too few points."""
    if len(xy) < 3:
        return None
    c, u, t, along = _row_frame(xy, solid)
    lo, hi = float(t.min()), float(t.max())
    for v in along[along > hi]:
        if v - hi > RACK_GAP_M:
            break
        hi = float(v)
    for v in along[along < lo][::-1]:
        if lo - v > RACK_GAP_M:
            break
        lo = float(v)
    return c + lo * u, c + hi * u


def obstacle_points(points: np.ndarray, top_m: float) -> np.ndarray:
    """(N, 2) ground positions of every depth point from just above the floor up to `top_m` (what a body that
    tall can hit: walls, racks, furniture; not a door's lintel overhead)."""
    p = points.reshape(-1, 3)
    ok = np.isfinite(p[:, 0]) & (p[:, 2] > OBSTACLE_Z_M) & (p[:, 2] < top_m)
    ok &= np.linalg.norm(p[:, :2], axis=1) < MAX_RANGE_M
    return p[ok, :2]


def low_objects(points: np.ndarray, cell_m: float = 0.2) -> list[tuple[np.ndarray, float]]:
    """Free-standing furniture in view: connected footprints of depth points whose whole column stays below
    LOW_TOP_M (walls and racks rise above it). Each as (footprint middle (2,), nearest distance), nearest first."""
    p = points.reshape(-1, 3)
    ok = np.isfinite(p[:, 0]) & (p[:, 2] > OBSTACLE_Z_M) & (np.linalg.norm(p[:, :2], axis=1) < MAX_RANGE_M)
    p = p[ok]
    if not len(p):
        return []
    ij = np.floor(p[:, :2] / cell_m).astype(int)
    ij -= ij.min(axis=0)
    shape = tuple(int(v) + 1 for v in ij.max(axis=0))
    top = np.zeros(shape)
    np.maximum.at(top, (ij[:, 0], ij[:, 1]), p[:, 2])
    low = ((top > 0) & (top < LOW_TOP_M)).astype(np.uint8)
    n, labels = cv2.connectedComponents(low, connectivity=8)
    out = []
    for k in range(1, n):
        keep = labels[ij[:, 0], ij[:, 1]] == k
        if keep.sum() < 4 * MIN_PIXELS:
            continue
        xy = p[keep, :2]
        mid = 0.5 * (np.percentile(xy, 2, axis=0) + np.percentile(xy, 98, axis=0))
        out.append((mid, float(np.min(np.linalg.norm(xy, axis=1)))))
    return sorted(out, key=lambda o: o[1])


def free_run(obstacles: np.ndarray, bearing_deg: float, half_width_m: float, max_m: float = MAX_RANGE_M) -> float:
    """How far (m) a disc of `half_width_m` can travel from the robot along `bearing_deg` before it meets a
    seen obstacle point; `max_m` when nothing is in the way."""
    b = math.radians(bearing_deg)
    ahead = np.array([math.cos(b), math.sin(b)])
    along = obstacles @ ahead
    lateral = np.abs(obstacles @ np.array([-ahead[1], ahead[0]]))
    hit = (along > 0) & (lateral < half_width_m)
    if not hit.any():
        return max_m
    # The disc touches a point at lateral offset l when its centre is sqrt(r^2 - l^2) short of it.
    return float(np.min(along[hit] - np.sqrt(half_width_m ** 2 - lateral[hit] ** 2)))
