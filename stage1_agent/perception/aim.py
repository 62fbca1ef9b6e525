"""Where a route that ends at a landmark should stop, from what I_0's depth shows around it.

"At the shelf" is not inside it: the robot stops at the free spot nearest the landmark's middle that keeps a
comfortable clearance from everything depth shows (a marker's centre, since a pad is walked onto; the aisle
beside a rack's middle; a doorway). Seen faces are taken to hide up to `SHADOW_M` of object behind them, so
a goal never lands in what could be the back of a pallet.
"""

from __future__ import annotations

import copy
import math

import cv2
import numpy as np

from actionnav.envs.first_view import HEADROOM_M, LOW_RAY_M, SHADOW_M, seen_floor, shadow_geometry, shadow_points  # the world planner's own
from stage1_agent.perception.instances import MAX_RANGE_M, OBSTACLE_Z_M, free_run, obstacle_points

RESOLUTION_M = 0.1
COMFORT_M = 0.27  # clearance beyond the robot's radius at which "at the landmark" ends
SEARCH_M = 2.5  # how far from the landmark's middle a stopping spot may be
# Footprint sides (m) of unpainted obstacles an instruction may name; the one across the line of sight is
# measured, the other is then the depth the route must pass.
FOOTPRINT_M = {"pallet": (1.2, 1.0), "box": (0.7, 0.7), "chair": (0.48, 0.48), "table": (0.8, 1.6),
               "cart": (1.0, 0.6), "bed": (0.96, 2.0)}
BEYOND_LANE_M = 0.3  # half the width of the lane in which an obstacle straight ahead is looked for
BEYOND_M = (1.3, 2.6)  # "stop on the other side": how far past the far face such a route ends
AISLE_END_PAST_M = 0.8  # an aisle's end lies this far past the last rack face beside the way
CORRIDOR_END_SHORT_M = 0.3  # a corridor's end is this far before its far wall
# A way off to the side ("go ahead, turn left"): seen surfaces binned along the way ...
OPENING_BIN_M = 0.25
SIDE_MIN_M = 0.25  # ... on the asked side (nearer the way than this is the robot's own lane) ...
WALL_MAX_M = 1.6  # ... the nearest within this is the wall beside the way ...
OPEN_BEYOND_M = 0.8  # ... and a stretch with nothing this close behind the wall's line ...
OPEN_MIN_M = 0.5  # ... at least this long (a 1.2 m doorway seen at a slant, a cross aisle) is the way off
CORNER_IN_M = 1.2  # a way off still open where the view ends (an aisle) is turned into this far past its start


class ViewMap:
    """Obstacles of I_0 (with their shadows) on a grid in the start frame, and each cell's clearance."""

    def __init__(self, obstacles: np.ndarray, extent_m: float = 16.0, shadows: np.ndarray | None = None,
                 directions: np.ndarray | None = None, low_rays: np.ndarray | None = None) -> None:
        """`obstacles` (N, 2) seen surfaces in the start frame; `shadows` (N,) how deep each one's object is
        taken to be behind it (default SHADOW_M) and `directions` (N, 2) which way (default: the viewing ray);
        `low_rays` (M, 2) floor a ray of the view passed low over: no assumed back stands there."""
        self.obstacles = obstacles
        self.origin = np.array([-2.0, -extent_m])
        n_x, n_y = int((extent_m + 2.0) / RESOLUTION_M) + 1, int(2 * extent_m / RESOLUTION_M) + 1
        occ = np.zeros((n_y, n_x), np.uint8)
        if len(obstacles):
            lengths = np.full(len(obstacles), SHADOW_M) if shadows is None else shadows
            if directions is None:
                directions = obstacles / np.maximum(np.linalg.norm(obstacles, axis=1, keepdims=True), 1e-6)
            behind = shadow_points(obstacles, lengths, directions, RESOLUTION_M)
            if low_rays is not None and len(low_rays) and len(behind):
                low = np.zeros((n_y, n_x), bool)
                lj, li = self._cells(low_rays)
                inside = (li >= 0) & (li < n_y) & (lj >= 0) & (lj < n_x)
                low[li[inside], lj[inside]] = True
                bj, bi = self._cells(behind)
                inside = (bi >= 0) & (bi < n_y) & (bj >= 0) & (bj < n_x)
                behind = behind[~inside | ~low[np.clip(bi, 0, n_y - 1), np.clip(bj, 0, n_x - 1)]]
            pts = np.concatenate([obstacles, behind])
            j, i = self._cells(pts)
            ok = (i >= 0) & (i < n_y) & (j >= 0) & (j < n_x)
            occ[i[ok], j[ok]] = 1
        self.clearance = _clearance(occ > 0)

    @classmethod
    def from_points(cls, points: np.ndarray, top_m: float, eye_m: float | None = None) -> ViewMap:
        """The map of I_0's lifted depth (H, W, 3), obstacles up to `top_m` (what the body can hit), with each
        object's shadow cut at its top's far edge where its top shows, straight into its face
        (`first_view.shadow_geometry`), and, given the camera's height `eye_m`, none where a ray passed under
        `first_view.LOW_RAY_M` (the world planner's rule)."""
        ok = np.isfinite(points[..., 0]) & (points[..., 2] > OBSTACLE_Z_M) & (points[..., 2] < top_m)
        ok &= np.linalg.norm(np.nan_to_num(points[..., :2], nan=np.inf), axis=-1) < MAX_RANGE_M
        lengths, directions = shadow_geometry(points, ok, np.zeros(2))
        low = None
        if eye_m is not None and points.shape[0] == points.shape[1]:
            eye = np.array([0.0, 0.0, eye_m])
            world = np.nan_to_num(points.reshape(-1, 3), nan=0.0)
            reach = np.where(np.isfinite(points[..., 0]).reshape(-1), np.linalg.norm(world - eye, axis=1), 0.0)
            low = seen_floor(world, reach, eye, points.shape[0], below_m=LOW_RAY_M)
        return cls(obstacle_points(points, top_m), shadows=lengths[ok], directions=directions[ok], low_rays=low)

    @classmethod
    def seen_by(cls, points: np.ndarray, camera_height_m: float, body_height_m: float) -> ViewMap:
        """`from_points` for a robot: obstacles up to what its body (or its camera) can hit, + HEADROOM_M (a
        door's lintel overhead is no obstacle), with the low-ray rule from its camera's height."""
        return cls.from_points(points, max(body_height_m, camera_height_m) + HEADROOM_M, eye_m=camera_height_m)

    def with_obstacles(self, points: np.ndarray) -> ViewMap:
        """This map with `points` (N, 2) also taken as obstacles (no shadows): a landmark's footprint where depth
        shows only its upper part (a rack behind a pallet still stands on the floor)."""
        out = copy.copy(self)
        ny, nx = self.clearance.shape
        j, i = self._cells(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        if ok.any():
            occ = np.zeros((ny, nx), bool)
            occ[i[ok], j[ok]] = True
            out.clearance = np.minimum(self.clearance, _clearance(occ))
        return out

    def _cells(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.round((pts - self.origin) / RESOLUTION_M).astype(int)
        return ij[:, 0], ij[:, 1]

    def stop_near(self, centre: np.ndarray, radius_m: float, cone_deg: float = 180.0,
                  comfort_m: float | None = None, ahead_weight: float = 0.0) -> np.ndarray | None:
        """The spot nearest `centre` with `radius_m` + COMFORT_M (or `comfort_m`) of clearance, within SEARCH_M
        of it and `cone_deg` of straight ahead; `ahead_weight` (per metre off the way ahead) favours spots
        on the line of a straight route."""
        ny, nx = self.clearance.shape
        jj, ii = np.meshgrid(np.arange(nx), np.arange(ny))
        xy = np.stack([self.origin[0] + jj * RESOLUTION_M, self.origin[1] + ii * RESOLUTION_M], axis=-1)
        d = np.linalg.norm(xy - centre[None, None], axis=-1)
        ok = (self.clearance >= radius_m + (COMFORT_M if comfort_m is None else comfort_m)) & (d <= SEARCH_M) & (xy[..., 0] > 0.0)
        ok &= np.abs(np.degrees(np.arctan2(xy[..., 1], xy[..., 0]))) <= cone_deg
        if not ok.any():
            return None
        # Nearest the middle; between equally near spots, the one nearer the robot (the side it sees).
        score = np.where(ok, d + 0.01 * np.linalg.norm(xy, axis=-1) + ahead_weight * np.abs(xy[..., 1]), np.inf)
        i, j = np.unravel_index(int(np.argmin(score)), score.shape)
        return xy[i, j]

    def hit(self, bearing_deg: float, radius_m: float) -> float:
        """How far ahead along `bearing_deg` the robot's disc meets a seen obstacle."""
        return free_run(self.obstacles, bearing_deg, radius_m)

    def opening(self, side: float, ahead_m: float) -> tuple[float, float] | None:
        """The first way off to `side` (+1 left, -1 right) along the way ahead, up to `ahead_m`: (how far
        ahead its middle is, how far to the side the wall before it stood), or None.

        The seen surfaces are binned along the way; the wall beside it is the nearest one on that side. An
        opening (a doorway, a cross aisle, a rack's end) is a stretch after a seen wall where nothing stands
        within OPEN_BEYOND_M behind the wall's line. Bins before the first seen wall are outside the field
        of view, not open. A stretch still open where the view ends (an aisle) is taken CORNER_IN_M in."""
        lateral = side * self.obstacles[:, 1]
        xs = self.obstacles[:, 0]
        wall = start = None
        for x0 in np.arange(0.0, max(ahead_m, 0.0), OPENING_BIN_M):
            inside = (xs >= x0) & (xs < x0 + OPENING_BIN_M) & (lateral > SIDE_MIN_M)
            near = float(lateral[inside].min()) if inside.any() else math.inf
            if wall is None:
                wall = near if near <= WALL_MAX_M else None
            elif near > wall + OPEN_BEYOND_M:
                start = x0 if start is None else start
            else:
                if start is not None and x0 - start >= OPEN_MIN_M:
                    return 0.5 * (start + x0), wall
                wall, start = near, None
        if wall is not None and start is not None and ahead_m - start >= OPEN_MIN_M:
            return start + min(0.5 * (ahead_m - start), CORNER_IN_M), wall
        return None


def corridor_end(view: ViewMap, radius_m: float, aisle: bool) -> tuple[np.ndarray, str]:
    """The end of the aisle or corridor the robot faces: past the last rack face beside the way (an aisle;
    racks end a cross aisle's width, 2.4-2.9 m, before the far wall), or just short of the far wall (a corridor)."""
    wall = view.hit(0.0, radius_m) + radius_m
    if not aisle:
        return np.array([wall - CORRIDOR_END_SHORT_M, 0.0]), f"far wall {wall:.2f} m ahead"
    obs = view.obstacles
    ends = []
    for sign in (1.0, -1.0):
        side = np.sort(obs[(obs[:, 0] > 0.3) & (obs[:, 0] < wall - 1.0) & (sign * obs[:, 1] > radius_m) & (sign * obs[:, 1] < 2.0), 0])
        if len(side):
            gaps = np.flatnonzero(np.diff(side) > 0.6)  # the side structure runs on without a break up to here
            ends.append(float(side[gaps[0]] if len(gaps) else side[-1]))
    end = float(np.clip(max(ends) + AISLE_END_PAST_M, wall - 2.1, wall - 1.6)) if ends else wall - 1.85
    return np.array([end, 0.0]), f"far wall {wall:.2f} m ahead, rack faces beside the way end {max(ends, default=float('nan')):.2f} m"


def object_ahead(view: ViewMap, half_width_m: float) -> tuple[np.ndarray, float] | None:
    """The first thing depth shows in a lane of `half_width_m` either side of the way ahead: (its near face's
    middle, forward / left), and its distance; None when the lane is clear."""
    obs = view.obstacles
    lane = obs[(obs[:, 0] > 0.2) & (np.abs(obs[:, 1]) < half_width_m)]
    if not len(lane):
        return None
    near = float(lane[:, 0].min())
    face = lane[lane[:, 0] < near + 0.5]
    return np.array([near, float(np.median(face[:, 1]))]), near


def _clearance(occ: np.ndarray) -> np.ndarray:
    """Each cell's distance (m) to the nearest occupied cell of the boolean grid `occ` (far, where none is)."""
    free = np.where(occ, 0, 255).astype(np.uint8)
    cells = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) if occ.any() else np.full(occ.shape, 1e6)
    return np.maximum(cells.astype(np.float64) - 0.5, 0.0) * RESOLUTION_M


def beyond(view: ViewMap, kind: str) -> tuple[float, float] | None:
    """(near face, depth along the way) of the obstacle a route goes past: the first thing depth shows
    straight ahead, as deep as the kind's footprint turned a little off the way (its mean side, +0.1 m). Where
    the line straight ahead meets nothing (it passes just by the obstacle's edge), the first thing in a lane
    of BEYOND_LANE_M either side of it."""
    near = view.hit(0.0, 0.02) + 0.05
    if near >= 12.0 and (lane := object_ahead(view, BEYOND_LANE_M)) is not None:
        near = lane[1] + 0.05
    if near >= 12.0:
        return None
    return near, obstacle_depth(kind)


def obstacle_depth(kind: str) -> float:
    """How deep (m) an obstacle of this kind is along a route past it: its footprint's mean side, turned a
    little off the way (+0.1 m)."""
    sides = FOOTPRINT_M.get(kind, (1.0, 1.0))
    return 0.5 * (sides[0] + sides[1]) + 0.1
