"""Planning on a partial map: what the first view never showed costs more than seen floor, and a route
round a corner passes where a look saw its goal from."""

from __future__ import annotations

import math

import numpy as np
import pytest

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.expert import ExpertParams, plan_via_route
from actionnav.envs.first_view import first_view, first_view_grid
from actionnav.envs.planning import OccupancyGrid, box_distance, plan_path
from actionnav.envs.tasks import make_task_suite


def _open_grid(unknown: np.ndarray | None) -> OccupancyGrid:
    return OccupancyGrid((0.0, 0.0), 0.1, np.full((61, 61), 10.0), 0.3, unknown)


def test_unknown_cells_cost_more_than_seen_floor_and_shortcuts_keep_to_seen_floor():
    unknown = np.zeros((61, 61), bool)
    unknown[20:41, 20:41] = True  # an unseen block between start and goal; seen floor round it
    start, goal = np.array([0.5, 3.0]), np.array([5.5, 3.0])
    known = plan_path(_open_grid(None), start, goal)
    partial = plan_path(_open_grid(unknown), start, goal)
    grid = _open_grid(unknown)
    assert grid.unknown_length(known) == pytest.approx(2.0, abs=0.15)  # straight through the block
    assert grid.unknown_length(partial) < 0.3  # round it over seen floor
    assert np.abs(partial[:, 1] - 3.0).max() > 0.9  # a real detour, not a straight line
    assert _open_grid(None).unknown_length(known) == 0.0


def test_a_goal_in_unknown_space_is_reached_over_seen_floor_as_far_as_it_leads():
    unknown = np.ones((61, 61), bool)
    unknown[25:36, :] = False  # a seen corridor along x; everything else never seen
    grid = _open_grid(unknown)
    route = plan_path(grid, np.array([0.5, 3.0]), np.array([5.0, 5.5]))
    assert route is not None and np.allclose(route[-1], [5.0, 5.5])
    # Up the seen corridor first, then into the unknown: never the diagonal across it.
    diagonal = grid.unknown_length(np.array([[0.5, 3.0], [5.0, 5.5]]))
    assert grid.unknown_length(route) < 0.8 * diagonal
    at = route[np.argmin(np.abs(route[:, 0] - 2.5))]
    assert abs(at[1] - 3.0) < 0.5


@pytest.fixture(scope="module")
def g1_task():
    return make_task_suite("g1", "val")[20]


def test_first_view_sees_the_floor_ahead_and_not_behind(g1_task):
    emb = get_embodiment("g1")
    view = first_view(g1_task)
    grid = first_view_grid(g1_task, emb.radius, view=view)
    x, y, _, yaw = g1_task.start_pose
    behind = np.array([x - 2.0 * math.cos(yaw), y - 2.0 * math.sin(yaw)])
    ahead = np.array([x + 1.0 * math.cos(yaw), y + 1.0 * math.sin(yaw)])
    assert grid.unknown[grid.to_cell(behind)] and not grid.unknown[grid.to_cell(ahead)]
    # Seen floor is floor: off every solid box, and inside the field of view (or under the robot).
    assert np.mean(box_distance(g1_task.scene(), view.seen) > 0.0) > 0.98
    bearing = np.degrees(np.arctan2(view.seen[:, 1] - y, view.seen[:, 0] - x) - yaw)
    bearing = (bearing + 180) % 360 - 180
    far = np.hypot(view.seen[:, 0] - x, view.seen[:, 1] - y) > 1.0
    assert np.abs(bearing[far]).max() < 60
    assert first_view_grid(g1_task, emb.radius, points=view.points).unknown is None  # bare points: no partial map


def test_a_via_route_passes_its_point_and_ends_at_the_goal(g1_task):
    emb = get_embodiment("g1")
    view = first_view(g1_task)
    x, y, _, yaw = g1_task.start_pose
    via = (x + 1.5 * math.cos(yaw + 0.6), y + 1.5 * math.sin(yaw + 0.6))
    route = plan_via_route(g1_task, emb, ExpertParams(), via, lambda inflate: first_view_grid(g1_task, inflate, view=view))
    assert np.linalg.norm(route - np.array(via), axis=1).min() < 0.1
    assert np.allclose(route[0], [x, y]) and np.allclose(route[-1], g1_task.goal.position)


def test_an_object_whose_top_is_seen_casts_no_shadow_past_its_far_edge():
    """A box 1 m deep and 0.5 m tall, seen from 1.2 m up: its top shows how deep it is, so nothing past
    its back is taken for it; a tall face (a wall) keeps the full shadow."""
    from actionnav.envs.first_view import SHADOW_M, shadow_geometry

    rows = 40
    # One image column, bottom row first in the world: the box's front face (x = 2), then its top (x 2..3).
    face = [(2.0, 0.0, z) for z in np.linspace(0.1, 0.5, 15)]
    top = [(x, 0.0, 0.5) for x in np.linspace(2.0, 3.0, 15)]
    wall = [(6.0, 0.0, z) for z in np.linspace(0.6, 2.0, rows - 30)]
    col = np.array((face + top + wall)[::-1], dtype=np.float64)  # image rows run top to bottom
    points = np.repeat(col[:, None, :], 3, axis=1)
    points[:, 0, 1] -= 0.05
    points[:, 2, 1] += 0.05
    lengths = shadow_geometry(points, np.ones(points.shape[:2], bool), np.zeros(2))[0][:, 1][::-1]
    assert np.all(lengths[:15] <= 1.15) and np.all(lengths[:15] >= 0.9)  # the face: only as deep as the top
    assert np.all(lengths[15:30] <= 1.15)
    np.testing.assert_allclose(lengths[30:], SHADOW_M)  # the wall behind: no top seen, the full shadow


def test_a_seen_gap_at_a_tighter_clearance_beats_a_detour_through_the_unseen(g1_task):
    """A wall across the way with a gap that only a tighter clearance passes: the partial-map route squeezes
    through what was seen rather than go round through what was never seen (the full map detours)."""
    from dataclasses import replace

    from actionnav.envs.expert import plan_task_route

    emb = get_embodiment("g1")
    x0, y0 = g1_task.start_pose[:2]
    task = replace(g1_task, start_pose=(x0, y0, g1_task.start_pose[2], 0.0), goal=replace(g1_task.goal, position=(x0 + 4.0, y0)))
    known = _wall_map(x0, y0, gap_cells=7)  # a 0.7 m gap at y0 (centre cells 0.35 m from the wall ends)
    route, _ = plan_task_route(task, emb, ExpertParams(), known)
    at_wall = route[np.argmin(np.abs(route[:, 0] - (x0 + 2.0)))]
    assert abs(at_wall[1] - y0) < 0.1  # through the gap
    full = replace(known(emb.radius), unknown=None)
    detour, _ = plan_task_route(task, emb, ExpertParams(), lambda inflate: replace(full, inflate=inflate))
    assert np.abs(detour[:, 1] - y0).max() > 1.0  # with nothing unseen the standard clearance goes round


def _wall_map(x0: float, y0: float, gap_cells: int):
    """inflate -> a grid with a wall across the way at x0 + 2 (y0 -/+ 3 m) with a gap of `gap_cells` 0.1 m cells
    at y0, of which only a 2 m band along the way was seen."""
    import cv2

    n, res = 81, 0.1
    wall = np.zeros((n, n), np.uint8)
    wall[10:71, 60] = 1
    wall[40 - gap_cells // 2:40 - gap_cells // 2 + gap_cells, 60] = 0
    clearance = (cv2.distanceTransform(np.where(wall > 0, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) - 0.5) * res
    unknown = np.ones((n, n), bool)
    unknown[30:51, :] = False
    return lambda inflate: OccupancyGrid((x0 - 4.0, y0 - 4.0), res, np.maximum(clearance, 0.0), inflate, unknown)


def test_a_gap_that_only_shallower_assumed_backs_open_beats_a_detour_through_the_unseen(g1_task):
    """The deep guess of what hides behind seen faces closes the wall; the map's `squeeze` (objects assumed
    less deep) leaves a 1 m gap. The planner takes it rather than go round through what was never seen,
    and without a `squeeze` it goes round."""
    from dataclasses import dataclass, replace

    from actionnav.envs.expert import plan_task_route

    emb = get_embodiment("g1")
    x0, y0 = g1_task.start_pose[:2]
    task = replace(g1_task, start_pose=(x0, y0, g1_task.start_pose[2], 0.0), goal=replace(g1_task.goal, position=(x0 + 4.0, y0)))
    closed, open_ = _wall_map(x0, y0, gap_cells=0), _wall_map(x0, y0, gap_cells=11)

    @dataclass(frozen=True)
    class Partial:
        def __call__(self, inflate: float) -> OccupancyGrid:
            return closed(inflate)

        def squeeze(self, inflate: float) -> OccupancyGrid:
            return open_(inflate)

    route, grid = plan_task_route(task, emb, ExpertParams(), Partial())
    at_wall = route[np.argmin(np.abs(route[:, 0] - (x0 + 2.0)))]
    assert abs(at_wall[1] - y0) < 0.15 and grid.clearance_at(np.array([x0 + 2.0, y0])) > 0.4
    detour, _ = plan_task_route(task, emb, ExpertParams(), closed)
    assert np.abs(detour[:, 1] - y0).max() > 2.5  # round the wall's end


def test_a_shallower_guess_of_the_hidden_backs_keeps_every_seen_face_and_casts_less(g1_task):
    from actionnav.envs.first_view import SHALLOW_SHADOW_M

    deep, shallow = first_view(g1_task), first_view(g1_task, shadow_m=SHALLOW_SHADOW_M)
    assert shallow.faces == deep.faces > 0
    np.testing.assert_array_equal(shallow.points[:shallow.faces], deep.points[:deep.faces])
    assert 0 < len(shallow.points) - shallow.faces < len(deep.points) - deep.faces
    # every assumed back point lies within the shallow depth of some seen face
    faces = shallow.points[:shallow.faces]
    behind = shallow.points[shallow.faces + shallow.edges:][::25]
    nearest = np.min(np.linalg.norm(behind[:, None] - faces[None], axis=-1), axis=1)
    assert nearest.max() <= SHALLOW_SHADOW_M + 1e-6


def test_a_doorway_is_not_closed_by_its_lintel_overhead():
    # Hospital start view with a doorway on the left: its lintel (1.7-3.2 m up) is above the G1's body
    nav = next(t for t in make_task_suite("g1", "train", "path_following") if t.task_id == "g1_train_path_following_001")
    door = np.asarray(nav.scene().landmark("door2").position)
    view = first_view(nav)
    assert view.faces > 0
    gap = np.linalg.norm(view.points[:view.faces] - door, axis=1)
    assert gap.min() > 0.45  # the jambs stand 0.6 m either side; nothing seen in between


def test_a_passage_the_plan_saw_open_lifts_the_assumed_backs_along_it_but_keeps_what_was_seen():
    from actionnav.envs.first_view import FirstView
    from stage1_agent.generators.sim import PASSAGE_M, _open_passage

    faces = np.array([[1.0, 0.05], [3.0, 2.0]])
    shadows = np.array([[1.0, 0.2], [1.0, 1.4], [2.0, 0.3]])  # two on the way from (0, 0) to (2, 0), one off it
    view = FirstView(np.concatenate([faces, shadows]), np.zeros((0, 2)), faces=2)
    opened = _open_passage(view, np.array([0.0, 0.0]), np.array([2.0, 0.0]))
    assert opened.faces == 2 and np.array_equal(opened.points[:2], faces)  # seen surfaces stay
    assert opened.points[2:].tolist() == [[1.0, 1.4]]  # only the assumed back off the passage stays
    assert len(opened.seen) >= 20 and np.abs(opened.seen[:, 1]).max() == 0.0  # the passage itself is seen floor
    assert PASSAGE_M >= get_embodiment("g1").radius


def _face_image(ground: np.ndarray, rows: int = 12) -> np.ndarray:
    """(rows, W, 3) world points of upright faces: one ground point (x, y) per column, 0.1-1.2 m high."""
    z = np.linspace(1.2, 0.1, rows)
    return np.concatenate([np.repeat(ground[None, :, :], rows, axis=0), np.repeat(z[:, None, None], len(ground), axis=1)], axis=2)


def test_a_face_the_image_edge_cuts_off_goes_on_along_its_own_line_out_of_view():
    """A rack 1.4 m to the left, seen from 1.5 m ahead on (the view's left edge), is taken to go on back to
    beside the robot; a wall across the way that the edge cuts goes on sideways, not toward the robot."""
    from actionnav.envs.first_view import EDGE_RUN_M, edge_runs

    rack = np.stack([1.5 + 0.2 * np.arange(8), np.full(8, 1.4)], axis=1)  # left image edge first
    points = _face_image(rack)
    seen = np.zeros(points.shape[:2], bool)
    seen[:, :4] = True  # the rack fills the left of the view; the rest is floor
    runs = edge_runs(points, seen, np.zeros(2))
    assert len(runs) and np.allclose(runs[:, 1], 1.4, atol=0.05)
    # From the outermost column with a surface normal (1.7 m ahead) back along the rack, never forward.
    assert runs[:, 0].max() < 1.7 and runs[:, 0].min() == pytest.approx(1.7 - EDGE_RUN_M, abs=0.05)
    wall = np.stack([np.full(8, 5.0), np.linspace(1.0, -1.0, 8)], axis=1)
    points = _face_image(wall)
    runs = edge_runs(points, np.ones(points.shape[:2], bool), np.zeros(2))
    assert np.allclose(runs[:, 0], 5.0, atol=0.05)
    step = 2.0 / 7
    assert runs[:, 1].max() == pytest.approx(1.0 - step + EDGE_RUN_M, abs=0.05)
    assert runs[:, 1].min() == pytest.approx(-1.0 + step - EDGE_RUN_M, abs=0.05)
    assert not len(edge_runs(points, np.zeros(points.shape[:2], bool), np.zeros(2)))  # no face: nothing goes on


def test_a_grazing_top_whose_rows_jump_in_range_is_still_one_object():
    """The far edge of a pallet's top, seen at a grazing angle, lies further on than the row below it by more than
    a run break; at the same height it is still the top, so it casts no full shadow past the pallet."""
    from actionnav.envs.first_view import RUN_BREAK_M, shadow_geometry

    face = [(2.0, 0.0, z) for z in np.linspace(0.1, 0.5, 10)]
    top = [(x, 0.0, 0.5) for x in np.linspace(2.0, 2.6, 8)] + [(2.6 + RUN_BREAK_M + 0.1, 0.0, 0.5)]
    col = np.array((face + top)[::-1], dtype=np.float64)
    points = np.repeat(col[:, None, :], 3, axis=1)
    points[:, 0, 1] -= 0.05
    points[:, 2, 1] += 0.05
    lengths = shadow_geometry(points, np.ones(points.shape[:2], bool), np.zeros(2))[0][:, 1][::-1]
    assert lengths[-1] <= 0.15 and lengths.max() <= 1.15


def test_an_outline_pixel_casts_its_shadow_the_way_its_face_does_not_along_its_ray():
    """Pixels on an object's outline have no normal to trust; they take the into-the-face direction of the face
    pixels beside them at the same range, so the object's back does not fan out into the gap beside it."""
    from actionnav.envs.first_view import shadow_geometry

    rows, cols = 10, 9
    ys = np.linspace(0.4, -0.4, cols)  # a face 2 m ahead, head on, seen from 0.5 m to its right
    points = np.zeros((rows, cols, 3))
    points[..., 0] = 2.0
    points[..., 1] = ys[None, :] + 0.5
    points[..., 2] = np.linspace(1.0, 0.1, rows)[:, None]
    points[:, 0, 0] = 9.0  # the outline: the left column borders a wall far behind (no normal across the jump)
    points[:, 1, 0] = 2.0
    obstacle = np.ones((rows, cols), bool)
    obstacle[:, 0] = False
    _, direction = shadow_geometry(points, obstacle, np.zeros(2))
    straight_in = np.broadcast_to([1.0, 0.0], (rows - 4, 2))
    np.testing.assert_allclose(direction[2:-2, 1], straight_in, atol=1e-6)  # the outline column: straight in
    np.testing.assert_allclose(direction[2:-2, 4], straight_in, atol=1e-6)
