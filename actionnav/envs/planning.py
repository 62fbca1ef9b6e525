"""Free-space planning on an occupancy grid: inflation, cost-to-go fields, smoothed paths.

The scene's solid boxes are rasterised into a grid inflated by the robot radius plus a clearance
margin; a vectorised Bellman-Ford relaxation gives a cost-to-go field to the goal (numpy only, no
per-cell Python loop), paths follow its gradient and are shortened by line-of-sight shortcuts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from actionnav.envs.scenes import SceneSpec
from actionnav.geometry import wrap_angle

RESOLUTION = 0.1  # m per cell
UNKNOWN_COST = 2.5  # per-metre cost factor of cells a partial map has never seen (seen floor: 1)
SHORTCUT_UNKNOWN_SLACK_M = 0.3  # a shortcut may cross at most this much more unseen ground than the path it replaces
_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass(frozen=True)
class OccupancyGrid:
    """Grid over the scene; `clearance` is each cell centre's distance to the nearest solid box (m)."""

    origin: tuple[float, float]  # world (x, y) of cell (0, 0)'s centre
    resolution: float
    clearance: np.ndarray  # (ny, nx) float, metres
    inflate: float  # robot radius + clearance margin used for `free`
    unknown: np.ndarray | None = None  # (ny, nx) bool: never seen (a partial map's); None: every cell is known

    @property
    def free(self) -> np.ndarray:
        """(ny, nx) bool: the robot's centre may be here."""
        return self.clearance > self.inflate

    @property
    def shape(self) -> tuple[int, int]:
        return self.clearance.shape

    def to_cell(self, xy: np.ndarray) -> tuple[int, int]:
        j = int(round((xy[0] - self.origin[0]) / self.resolution))
        i = int(round((xy[1] - self.origin[1]) / self.resolution))
        ny, nx = self.shape
        return min(max(i, 0), ny - 1), min(max(j, 0), nx - 1)

    def to_world(self, i: int, j: int) -> np.ndarray:
        return np.array([self.origin[0] + j * self.resolution, self.origin[1] + i * self.resolution])

    def clearance_at(self, xy: np.ndarray) -> float:
        return float(self.clearance[self.to_cell(xy)])

    def is_free(self, xy: np.ndarray) -> bool:
        return bool(self.free[self.to_cell(xy)])

    def segment_free(self, a: np.ndarray, b: np.ndarray, inflate: float | None = None) -> bool:
        """True if every point of segment a-b keeps `inflate` (default: the grid's) from obstacles."""
        thr = self.inflate if inflate is None else inflate
        i, j = self._cells_along(a, b)
        return bool(np.all(self.clearance[i, j] > thr))

    def _cells_along(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of the cells under segment a-b, sampled every half cell."""
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / (0.5 * self.resolution))) + 1)
        pts = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None, :]
        j = np.clip(np.round((pts[:, 0] - self.origin[0]) / self.resolution).astype(int), 0, self.shape[1] - 1)
        i = np.clip(np.round((pts[:, 1] - self.origin[1]) / self.resolution).astype(int), 0, self.shape[0] - 1)
        return i, j

    def unknown_length(self, path: np.ndarray) -> float:
        """Metres of the polyline `path` (M, 2) that run over unknown cells (0 on a fully known grid)."""
        if self.unknown is None or len(path) < 2:
            return 0.0
        total = 0.0
        for a, b in zip(path[:-1], path[1:], strict=True):
            i, j = self._cells_along(a, b)
            total += float(np.mean(self.unknown[i, j])) * float(np.linalg.norm(b - a))
        return total


def box_distance(scene: SceneSpec, xy: np.ndarray) -> np.ndarray:
    """Distance (m) from points (..., 2) to the nearest solid box footprint (0 inside one)."""
    pts = np.asarray(xy, dtype=np.float64)
    best = np.full(pts.shape[:-1], np.inf)
    for b in scene.solid_boxes:
        x0, x1, y0, y1 = b.footprint
        dx = np.maximum(np.maximum(x0 - pts[..., 0], 0.0), pts[..., 0] - x1)
        dy = np.maximum(np.maximum(y0 - pts[..., 1], 0.0), pts[..., 1] - y1)
        best = np.minimum(best, np.hypot(dx, dy))
    xmin, xmax, ymin, ymax = scene.bounds  # the walls' inner faces
    wall = np.minimum.reduce([pts[..., 0] - xmin, xmax - pts[..., 0], pts[..., 1] - ymin, ymax - pts[..., 1]])
    return np.minimum(best, np.maximum(wall, 0.0))


def build_grid(scene: SceneSpec, inflate: float, resolution: float = RESOLUTION) -> OccupancyGrid:
    """Rasterise `scene` at `resolution`; cells closer than `inflate` to a box are not free."""
    xmin, xmax, ymin, ymax = scene.bounds
    xs = np.arange(xmin, xmax + 1e-9, resolution)
    ys = np.arange(ymin, ymax + 1e-9, resolution)
    gx, gy = np.meshgrid(xs, ys)  # (ny, nx)
    clearance = box_distance(scene, np.stack([gx, gy], axis=-1))
    return OccupancyGrid((float(xs[0]), float(ys[0])), resolution, clearance, float(inflate))


def _shift(a: np.ndarray, di: int, dj: int, fill: float) -> np.ndarray:
    """out[i, j] = a[i + di, j + dj] (fill outside)."""
    out = np.full_like(a, fill)
    ny, nx = a.shape
    out[max(0, -di):ny - max(0, di), max(0, -dj):nx - max(0, dj)] = a[max(0, di):ny - max(0, -di) or ny, max(0, dj):nx - max(0, -dj) or nx]
    return out


def cell_cost(grid: OccupancyGrid, preferred_clearance: float = 0.6, weight: float = 2.0,
              noise: np.ndarray | None = None) -> np.ndarray:
    """(ny, nx) per-metre traversal cost: 1 in open space, higher near obstacles (keeps paths centred)."""
    margin = np.clip(1.0 - (grid.clearance - grid.inflate) / preferred_clearance, 0.0, 1.0)
    cost = 1.0 + weight * margin**2
    if grid.unknown is not None:
        cost = np.where(grid.unknown, cost * UNKNOWN_COST, cost)
    if noise is not None:
        cost = cost * (1.0 + noise)
    return np.where(grid.free, cost, np.inf)


def cost_to_go(grid: OccupancyGrid, goal_xy: np.ndarray, cost: np.ndarray | None = None) -> np.ndarray:
    """(ny, nx) cost of the cheapest 8-connected path from each cell to the goal (inf: unreachable)."""
    cost = cell_cost(grid) if cost is None else cost
    ny, nx = grid.shape
    padded = np.full((ny + 2, nx + 2), np.inf)  # inf border: no need for bounds checks
    gi, gj = nearest_free_cell(grid, goal_xy)
    padded[gi + 1, gj + 1] = 0.0
    field = padded[1:-1, 1:-1]  # view: updated in place
    # Edge cost to each neighbour: length times the mean cell cost (inf into or out of obstacles).
    edges = []
    for di, dj in _NEIGHBOURS:
        nb_cost = _shift(cost, di, dj, np.inf)
        edges.append((di, dj, grid.resolution * math.hypot(di, dj) * 0.5 * (cost + nb_cost)))
    best = np.empty_like(field)
    for _ in range(4 * (ny + nx)):
        np.copyto(best, field)
        for di, dj, edge in edges:
            np.minimum(best, padded[1 + di:ny + 1 + di, 1 + dj:nx + 1 + dj] + edge, out=best)
        if np.array_equal(best, field):
            break
        np.copyto(field, best)
    return field.copy()


def nearest_free_cell(grid: OccupancyGrid, xy: np.ndarray) -> tuple[int, int]:
    """The free cell closest to `xy` (the cell itself when free)."""
    i, j = grid.to_cell(np.asarray(xy, dtype=np.float64))
    free = grid.free
    if free[i, j]:
        return i, j
    ii, jj = np.nonzero(free)
    if len(ii) == 0:
        raise ValueError("grid has no free cell")
    k = int(np.argmin((ii - i) ** 2 + (jj - j) ** 2))
    return int(ii[k]), int(jj[k])


def descend(grid: OccupancyGrid, field: np.ndarray, start_xy: np.ndarray, max_cells: int = 5000) -> np.ndarray | None:
    """Follow the cost-to-go field downhill from `start_xy`; (M, 2) cell-centre path or None."""
    i, j = nearest_free_cell(grid, start_xy)
    if not np.isfinite(field[i, j]):
        return None
    cells = [(i, j)]
    ny, nx = grid.shape
    for _ in range(max_cells):
        if field[i, j] == 0.0:
            break
        best, nxt = field[i, j], None
        for di, dj in _NEIGHBOURS:
            a, b = i + di, j + dj
            if 0 <= a < ny and 0 <= b < nx and field[a, b] < best:
                best, nxt = field[a, b], (a, b)
        if nxt is None:
            break
        i, j = nxt
        cells.append(nxt)
    return np.array([grid.to_world(a, b) for a, b in cells])


def shortcut(grid: OccupancyGrid, path: np.ndarray, margin: float = 0.08) -> np.ndarray:
    """Greedy line-of-sight shortening: from each kept waypoint, jump to the farthest visible one.

    Shortcuts keep `margin` beyond the grid's inflation where the raw path allows it, so that a
    tracking controller that cuts corners a little still stays clear. On a partial map a shortcut may not
    cross more unseen ground than the stretch of path it replaces (it would cut a corner the map never showed).
    """
    if len(path) <= 2:
        return path
    out = [path[0]]
    k, n = 0, len(path)
    along = None  # unseen metres of the path up to each of its points
    if grid.unknown is not None:
        along = np.concatenate([[0.0], np.cumsum([grid.unknown_length(path[q:q + 2]) for q in range(n - 1)])])
    while k < n - 1:
        thr = grid.inflate + margin if grid.clearance_at(path[k]) > grid.inflate + margin else grid.inflate
        m = k + 1
        while m + 1 < n and grid.segment_free(path[k], path[m + 1], thr) and _no_new_unknown(grid, path, along, k, m + 1):
            m += 1
        out.append(path[m])
        k = m
    return np.array(out)


def _no_new_unknown(grid: OccupancyGrid, path: np.ndarray, along: np.ndarray | None, k: int, m: int) -> bool:
    """Whether the straight line path[k] -> path[m] crosses no more unseen ground than the path between them."""
    if along is None:
        return True
    return grid.unknown_length(path[[k, m]]) <= along[m] - along[k] + SHORTCUT_UNKNOWN_SLACK_M


def resample(path: np.ndarray, spacing: float = 0.05) -> np.ndarray:
    """Points every `spacing` metres along a polyline (first and last point kept)."""
    if len(path) < 2:
        return path.copy()
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < 1e-9:
        return path[:1].copy()
    q = np.append(np.arange(0.0, s[-1], spacing), s[-1])
    return np.stack([np.interp(q, s, path[:, 0]), np.interp(q, s, path[:, 1])], axis=1)


def path_length(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))) if len(path) > 1 else 0.0


def plan_path(grid: OccupancyGrid, start_xy: np.ndarray, goal_xy: np.ndarray, cost: np.ndarray | None = None) -> np.ndarray | None:
    """Smoothed (M, 2) path from start to goal at 5 cm spacing, or None when unreachable."""
    start_xy, goal_xy = np.asarray(start_xy, float), np.asarray(goal_xy, float)
    if grid.segment_free(start_xy, goal_xy) and grid.unknown_length(np.stack([start_xy, goal_xy])) == 0.0:
        return resample(np.stack([start_xy, goal_xy]))
    field = cost_to_go(grid, goal_xy, cost)
    raw = descend(grid, field, start_xy)
    if raw is None:
        return None
    raw = np.concatenate([start_xy[None], raw, goal_xy[None]])
    return resample(shortcut(grid, raw))


def turn_angles(path: np.ndarray, min_turn_deg: float = 35.0, window: float = 1.0) -> list[float]:
    """Signed heading changes (rad, + = left) at the path's corners larger than `min_turn_deg`."""
    if len(path) < 3:
        return []
    pts = resample(path, 0.1)
    heading = np.arctan2(np.diff(pts[:, 1]), np.diff(pts[:, 0]))
    k = max(1, int(window / 0.1))
    turns: list[float] = []
    i = 0
    while i + 2 * k < len(heading):
        d = wrap_angle(heading[i + 2 * k] - heading[i])
        if abs(d) > math.radians(min_turn_deg):
            turns.append(float(d))
            i += 2 * k
        else:
            i += 1
    return turns
