"""What the first frame shows of the world: an occupancy grid from I_0's depth alone.

A real video generator sees one image and a prompt. The `sim` rehearsal therefore plans its route on this
grid, not on the scene: the first view's depth (standing in for monocular depth on a photo) is lifted into
3-D points, and those at obstacle height become occupied cells, each with a short shadow behind it (a
seen face is taken to belong to an object up to `SHADOW_M` deep). The floor the view's rays cross on
their way to what they hit is *seen* free; everything else the first frame does not show (outside the
field of view, farther behind) is *unknown*: a planner may cross it, at a higher cost
(`planning.UNKNOWN_COST`), so routes keep to seen floor where it leads. Unseen obstacles are then met by
the physics when the route is driven, which is what a judge must catch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.planning import RESOLUTION, OccupancyGrid
from actionnav.envs.scenes import WALL_HEIGHT
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import NavTask

MAX_RANGE_M = 15.0  # depth beyond this (or the far plane) says nothing reliable
FLOOR_M, CEILING_MARGIN_M = 0.08, 0.15  # points this close to the floor or the ceiling are not obstacles
HALF_EXTENT_M = 14.0  # the grid covers this far around the start in x and y
SHADOW_M = 1.6  # how deep an object is assumed to be behind its visible face (a pallet turned off the way: ~1.4 m)
SHALLOW_SHADOW_M = 0.8  # ... where that closes the way: a pallet seen end on (a squeezing planner's second guess)
TOP_NORMAL_Z = 0.9  # a surface whose normal is this close to vertical faces up: an object's top, seen from above
RUN_BREAK_M = 0.3  # a range jump this large between neighbouring pixel rows ends one object's run in a column ...
FLAT_DZ_M = 0.03  # ... unless both are at this same height: a top seen at a grazing angle, each row further on
FACE_COS = 0.5  # a face seen within 60 deg of head-on casts its shadow straight into it, else along the ray
DEPTH_SIZE = 160  # depth image side (px): finer than a 0.1 m cell at the useful ranges
RAY_STEP_M = 0.1  # seen floor is sampled along each ray at this spacing (one grid cell)
RAY_STRIDE = 4  # ... from every 4th pixel row and column (neighbouring rays cross the same cells)
BODY_SEEN_M = 0.6  # the floor the robot stands on counts as seen
LOW_RAY_M = 1.0  # a ray this low over a cell would have hit the wall-high back a seen face is assumed to have
HEADROOM_M = 0.2  # structure higher than the body (or the camera) by more than this is overhead: a lintel, a beam
# A wall or rack face cut off by the image's side edge goes on out of view: along its own line, this far ...
EDGE_COLUMNS = 2  # ... for faces in the outermost pixel columns ...
EDGE_RUN_M = 2.0
EDGE_RANGE_M = 6.0  # ... seen this close (farther ones are not where a route starts) ...
EDGE_VERTICAL = 0.3  # ... whose normal is this close to horizontal (an upright face, not a top) ...
EDGE_SLANT = 0.3  # ... and not seen edge-on (the face's line leaves the view at least this steeply)


@dataclass(frozen=True)
class FirstView:
    """What the start view shows: obstacle points (visible faces first, then their shadows) and seen floor."""

    points: np.ndarray  # (N, 2) world x, y
    seen: np.ndarray  # (M, 2) world x, y of free floor the view's rays cross
    faces: int = 0  # how many of `points` are visible surfaces (the rest are guesses of what lies behind and beside)
    edges: int = 0  # how many of `points` after the faces are where faces the image edge cuts off go on (`edge_runs`)


def _normals(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) unit surface normals of a lifted depth image (z up) from its neighbours, and (H, W) whether
    each is trustworthy (no depth jump across the pixel's neighbours)."""
    du, dv = np.zeros_like(points), np.zeros_like(points)
    du[:, 1:-1] = points[:, 2:] - points[:, :-2]
    dv[1:-1] = points[2:] - points[:-2]
    normal = np.cross(du, dv)
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = normal / np.linalg.norm(normal, axis=-1, keepdims=True)
        smooth = (np.linalg.norm(du, axis=-1) < 2 * RUN_BREAK_M) & (np.linalg.norm(dv, axis=-1) < 2 * RUN_BREAK_M)
    return np.nan_to_num(normal), smooth & np.isfinite(normal).all(axis=-1)


BORROW_PX = 3  # a pixel whose own normal is not to be trusted (an object's outline) takes its neighbours' within this


def _borrowed(into: np.ndarray, facing: np.ndarray, rng: np.ndarray, want: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 2) the mean into-the-face direction of the facing pixels within BORROW_PX that lie at about the same
    range (the same object, not the wall behind its outline), and (H, W) where there are any; for `want` pixels.
    Without it an outline pixel casts its shadow along its viewing ray, and an object's back fans out sideways
    into the gap beside it."""
    h, w = facing.shape
    total, count = np.zeros((h, w, 2)), np.zeros((h, w))
    pad = BORROW_PX
    f = np.pad(facing, pad)
    d = np.pad(into, ((pad, pad), (pad, pad), (0, 0)))
    r = np.pad(np.nan_to_num(rng, nan=np.inf), pad, constant_values=np.inf)
    for di in range(-pad, pad + 1):
        for dj in range(-pad, pad + 1):
            sl = (slice(pad + di, pad + di + h), slice(pad + dj, pad + dj + w))
            ok = want & f[sl] & (np.abs(r[sl] - rng) < RUN_BREAK_M)
            total += np.where(ok[..., None], d[sl], 0.0)
            count += ok
    has = count > 0
    mean = total / np.maximum(count, 1)[..., None]
    norm = np.linalg.norm(mean, axis=-1, keepdims=True)
    return np.where(norm > 1e-6, mean / np.maximum(norm, 1e-9), 0.0), has & (norm[..., 0] > 0.5)


def shadow_geometry(points: np.ndarray, obstacle: np.ndarray, origin_xy: np.ndarray,
                    depth_m: float = SHADOW_M) -> tuple[np.ndarray, np.ndarray]:
    """How the object behind each obstacle pixel is taken to extend: (H, W) depth in metres and (H, W, 2)
    ground direction. The depth is `depth_m` or, where the same column's run of that object's pixels shows its
    top (an up-facing surface, seen from above: a pallet, a table), only as far as the top's far edge. The
    direction is straight into the face (against its normal), so a box's shadow does not fan out sideways
    past its corners and close the gap beside it; the viewing ray where the face is seen too obliquely, or
    the normal is not to be trusted. `points` (H, W, 3) has z up, `origin_xy` is the camera's ground position."""
    h, w, _ = points.shape
    ray = points[..., :2] - np.asarray(origin_xy)[None, None, :2]
    rng = np.linalg.norm(ray, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ray = np.nan_to_num(ray / rng[..., None])
    normal, smooth = _normals(points)
    top = obstacle & smooth & (np.abs(normal[..., 2]) > TOP_NORMAL_Z)
    into = -normal[..., :2]
    flat = np.linalg.norm(into, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        into = np.nan_to_num(into / flat[..., None])
    into = np.where((np.sum(into * ray, axis=-1) < 0)[..., None], -into, into)  # away from the camera
    facing = smooth & (flat > 0.7) & (np.sum(into * ray, axis=-1) > FACE_COS)
    borrowed, has = _borrowed(into, facing, rng, obstacle & ~facing)
    direction = np.where(facing[..., None], into, np.where((has & (np.sum(borrowed * ray, axis=-1) > FACE_COS))[..., None], borrowed, ray))
    out = np.where(obstacle, depth_m, 0.0)
    for j in np.flatnonzero(top.any(axis=0)):  # only columns that show a top can shorten a shadow
        col, r, z = obstacle[:, j], rng[:, j], points[:, j, 2]
        i = h - 1
        while i >= 0:  # bottom row up: near the floor first
            if not col[i]:
                i -= 1
                continue
            k = i
            while k > 0 and col[k - 1] and (abs(r[k - 1] - r[k]) < RUN_BREAK_M or abs(z[k - 1] - z[k]) < FLAT_DZ_M):
                k -= 1
            if top[k:i + 1, j].sum() >= 2:
                out[k:i + 1, j] = np.clip(np.max(r[k:i + 1]) - r[k:i + 1] + 0.1, 0.0, depth_m)
            i = k - 1
    return out, direction


def shadow_points(faces: np.ndarray, lengths: np.ndarray, directions: np.ndarray, step_m: float = 0.1) -> np.ndarray:
    """(M, 2) points every `step_m` behind each face point (N, 2) along its direction (N, 2), up to its length."""
    steps = np.arange(step_m, max(float(lengths.max(initial=0.0)), step_m) + 1e-9, step_m)  # (S,)
    pts = faces[:, None] + directions[:, None] * steps[None, :, None]  # (N, S, 2)
    return pts[steps[None, :] <= lengths[:, None] + 1e-9]


def edge_runs(points: np.ndarray, obstacle: np.ndarray, origin_xy: np.ndarray, step_m: float = RAY_STEP_M) -> np.ndarray:
    """(M, 2) points where the upright faces that the image's left and right edges cut off are taken to go on:
    from each face pixel in the outermost EDGE_COLUMNS, along the face's own line, the way that leaves the
    view, up to EDGE_RUN_M. A rack beside the robot that the view shows from 1.5 m ahead on is still there
    at 1 m. `points` (H, W, 3) has z up."""
    normal, smooth = _normals(points)
    h, w, _ = points.shape
    runs = []
    steps = np.arange(step_m, EDGE_RUN_M + 1e-9, step_m)
    for cols, side in ((slice(0, EDGE_COLUMNS), 1.0), (slice(w - EDGE_COLUMNS, w), -1.0)):  # left edge: + bearing
        ok = obstacle[:, cols] & smooth[:, cols] & (np.abs(normal[:, cols, 2]) < EDGE_VERTICAL)
        p = points[:, cols, :2][ok] - np.asarray(origin_xy)[None, :2]
        n = normal[:, cols, :2][ok]
        near = np.linalg.norm(p, axis=1)
        t = np.stack([-n[:, 1], n[:, 0]], axis=1)
        t = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
        turn = (p[:, 0] * t[:, 1] - p[:, 1] * t[:, 0]) / np.maximum(near, 1e-9)  # bearing gained per metre along t
        t = np.where((side * turn < 0)[:, None], -t, t)
        keep = (near < EDGE_RANGE_M) & (np.abs(turn) > EDGE_SLANT)
        if keep.any():
            runs.append((p[keep, None] + t[keep, None] * steps[None, :, None]).reshape(-1, 2) + np.asarray(origin_xy)[None, :2])
    return np.concatenate(runs) if runs else np.zeros((0, 2))


def first_view_points(task: NavTask, size: int = DEPTH_SIZE) -> np.ndarray:
    """(N, 2) world x, y of the obstacle surfaces visible in the task's start view, with their shadows."""
    return first_view(task, size).points


def first_view(task: NavTask, size: int = DEPTH_SIZE, shadow_m: float = SHADOW_M) -> FirstView:
    """Obstacle points and seen floor of the task's start view, from its depth alone; every seen object is
    taken to be `shadow_m` deep unless its top shows less."""
    return first_views(task, (shadow_m,), size)[0]


def first_views(task: NavTask, shadows_m: tuple[float, ...], size: int = DEPTH_SIZE) -> tuple[FirstView, ...]:
    """`first_view` for each assumed object depth in `shadows_m`, from one render of the start view."""
    sim = NavSim(task.scene(), get_embodiment(task.embodiment), task.start_pose, image_size=size)
    try:
        depth, pos, axes, fovy = sim.render_depth()
    finally:
        sim.close()
    h, w = depth.shape
    f = 0.5 * h / math.tan(math.radians(fovy) / 2.0)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    # Camera frame: x right, y up, looking along -z; depth is the distance along the view axis.
    cam = np.stack([(u - w / 2) / f * depth, -(v - h / 2) / f * depth, -depth], axis=-1)
    world = pos + cam.reshape(-1, 3) @ axes.T
    d = depth.reshape(-1)
    top = min(max(get_embodiment(task.embodiment).body_height, float(pos[2])) + HEADROOM_M, WALL_HEIGHT - CEILING_MARGIN_M)
    keep = (d > 0) & (d < MAX_RANGE_M) & (world[:, 2] > FLOOR_M) & (world[:, 2] < top)
    faces = world[keep, :2]
    seen, low = seen_floor(world, d, pos, size), seen_floor(world, d, pos, size, below_m=LOW_RAY_M)
    edges = edge_runs(world.reshape(h, w, 3), keep.reshape(h, w), pos[:2])
    edges = edges[~_on_cells(edges, seen)]  # floor the view shows is free whatever a face's line says
    views = []
    # The directions do not depend on the assumed depth, and a shallower depth only cuts every length to it.
    deepest, directions = shadow_geometry(world.reshape(h, w, 3), keep.reshape(h, w), pos[:2], max(shadows_m))
    deepest, directions = deepest.reshape(-1)[keep], directions.reshape(-1, 2)[keep]
    for shadow_m in shadows_m:
        shadow = shadow_points(faces, np.minimum(deepest, shadow_m), directions)
        # An object's assumed back never stands where a ray passed low enough that the object would have stopped it.
        shadow = shadow[~_on_cells(shadow, low)]
        views.append(FirstView(np.concatenate([faces, edges, shadow]), seen, len(faces), len(edges)))
    return tuple(views)


def _on_cells(points: np.ndarray, marks: np.ndarray, cell_m: float = RAY_STEP_M) -> np.ndarray:
    """(N,) whether each point falls in a `cell_m` cell that holds one of `marks` (both (., 2) world x, y)."""
    if not len(points) or not len(marks):
        return np.zeros(len(points), bool)
    cells = {(int(i), int(j)) for i, j in np.floor(marks / cell_m).astype(np.int64)}
    return np.array([(int(i), int(j)) in cells for i, j in np.floor(points / cell_m).astype(np.int64)], bool)


def seen_floor(world: np.ndarray, depth: np.ndarray, pos: np.ndarray, size: int, below_m: float | None = None) -> np.ndarray:
    """(M, 2) points along the rays from the camera to what each pixel hit (or the range limit); with
    `below_m`, only where the ray passes lower than that above the floor (and never the robot's own patch)."""
    grid = np.zeros((size, size), bool)
    grid[::RAY_STRIDE, ::RAY_STRIDE] = True
    ok = grid.reshape(-1) & (depth > 0)
    ends = world[ok]
    ray = ends - pos[None]
    scale = np.minimum(1.0, MAX_RANGE_M / np.maximum(depth[ok], 1e-6))  # rays to the far plane end at the range limit
    flat = np.linalg.norm(ray[:, :2], axis=1) * scale  # (R,) ground distance covered
    t = np.arange(0.0, MAX_RANGE_M + 1e-9, RAY_STEP_M)  # (S,)
    frac = t[None, :] / np.maximum(flat[:, None], 1e-6)  # (R, S) share of each ray's ground run
    keep = frac < 1.0
    pts = pos[None, None, :2] + (ray[:, None, :2] * scale[:, None, None]) * np.minimum(frac, 1.0)[..., None]
    if below_m is not None:
        height = pos[2] + ray[:, None, 2] * scale[:, None] * np.minimum(frac, 1.0)
        return pts[keep & (height < below_m)]
    body = np.stack(np.meshgrid(np.arange(-BODY_SEEN_M, BODY_SEEN_M + 1e-9, RAY_STEP_M),
                                np.arange(-BODY_SEEN_M, BODY_SEEN_M + 1e-9, RAY_STEP_M)), -1).reshape(-1, 2)
    return np.concatenate([pts[keep], pos[None, :2] + body])


def first_view_grid(task: NavTask, inflate: float, resolution: float = RESOLUTION,
                    points: np.ndarray | None = None, view: FirstView | None = None) -> OccupancyGrid:
    """Occupancy grid around the start with only the obstacles the first view shows; `clearance` is each
    cell's distance to the nearest seen obstacle point, `unknown` marks what the view never showed (given
    `view`; with bare `points` unseen space is simply free)."""
    pts = (view.points if view is not None else first_view_points(task)) if points is None else points
    x0, y0 = task.start_pose[0] - HALF_EXTENT_M, task.start_pose[1] - HALF_EXTENT_M
    n = int(round(2 * HALF_EXTENT_M / resolution)) + 1

    def raster(xy: np.ndarray) -> np.ndarray:
        out = np.zeros((n, n), np.uint8)
        if len(xy):
            j = np.round((xy[:, 0] - x0) / resolution).astype(int)
            i = np.round((xy[:, 1] - y0) / resolution).astype(int)
            ok = (i >= 0) & (i < n) & (j >= 0) & (j < n)
            out[i[ok], j[ok]] = 1
        return out

    occupied = raster(pts)
    unknown = None if view is None else (raster(view.seen) == 0) & (occupied == 0)
    # Distance (in cells) from each cell to the nearest occupied one; a cell's own point is half a cell away.
    free = np.where(occupied > 0, 0, 255).astype(np.uint8)
    cells = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) if occupied.any() else np.full((n, n), 1e6)
    clearance = np.maximum(cells.astype(np.float64) - 0.5, 0.0) * resolution
    return OccupancyGrid((float(x0), float(y0)), resolution, clearance, float(inflate), unknown)
