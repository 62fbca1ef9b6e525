"""Perception for Stage I: I_0's depth lifted into the start frame, instances by paint, kind and ordinal, where
a route stops at them, what a clip's pixels say about a blob's kind, and the floor's measured travel."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from actionnav.envs.tasks import NavTask, make_task_suite
from stage1_agent.depth_grounding import ground_in_depth, rack_body
from stage1_agent.intent import parse_instruction
from stage1_agent.perception import Camera, camera_for, lift, sight_all
from stage1_agent.perception.aim import ViewMap, beyond
from stage1_agent.perception.instances import Instance, find_instances, obstacle_points
from stage1_agent.perception.sighting import horizon_row
from stage1_agent.records import MotionPlan
from stage1_agent.targets import instruction_target
from stage1_agent.tasks import first_depth, first_image, task_from_nav

os.environ.setdefault("MUJOCO_GL", "egl")


def _start_frame(task: NavTask, xy: tuple[float, float]) -> np.ndarray:
    """World (x, y) -> (forward, left) from the task's start pose (the test's truth, never the code's)."""
    x, y, _, yaw = task.start_pose
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = xy[0] - x, xy[1] - y
    return np.array([c * dx + s * dy, -s * dx + c * dy])


def _by_id(task_id: str) -> NavTask:
    split, cat = task_id.split("_")[1], task_id.split("_", 2)[2].rsplit("_", 1)[0]
    return next(t for t in make_task_suite("g1", split, cat) if t.task_id == task_id)


def _seen(nav: NavTask):
    task = task_from_nav(nav, with_image=False)
    image, depth = first_image(task), first_depth(task)
    return task, image, depth, lift(depth, camera_for(nav.embodiment))


def test_lifted_depth_puts_the_floor_at_zero_and_a_marker_where_the_scene_has_it():
    nav = next(t for t in make_task_suite("g1", "train", "straight_line") if t.landmark and t.landmark.startswith("marker"))
    _, image, depth, points = _seen(nav)
    assert depth.shape == image.shape[:2] and points.shape == (*depth.shape, 3)
    assert abs(float(np.nanmedian(points[-10:, :, 2]))) < 0.02  # the bottom rows see the floor
    colour = nav.landmark.split("_")[1]
    markers = [i for i in find_instances(image, points, colour) if i.kind == "marker"]
    truth = _start_frame(nav, nav.scene().landmark(nav.landmark).position)
    assert markers and min(np.linalg.norm(np.asarray(i.centre) - truth) for i in markers) < 0.25


def test_one_paint_on_a_door_and_on_a_floor_pad_is_told_apart_by_shape():
    # In this hospital start view the blue door frame and the blue marker are both in sight.
    nav = _by_id("g1_train_path_following_001")
    _, image, _, points = _seen(nav)
    kinds = {i.kind: i for i in find_instances(image, points, "blue")}
    assert {"marker", "door"} <= set(kinds)
    assert kinds["marker"].top_m < 0.06 and kinds["door"].top_m > 2.0
    for name, inst in (("marker_blue", kinds["marker"]),):
        assert np.linalg.norm(np.asarray(inst.centre) - _start_frame(nav, nav.scene().landmark(name).position)) < 0.3


def test_two_racks_of_one_row_are_two_shelves_and_the_ordinal_picks_one():
    nav = _by_id("g1_train_straight_line_005")  # "the first orange shelf": its row is split in two racks
    task, image, depth, points = _seen(nav)
    shelves = [i for i in find_instances(image, points, "orange") if i.kind == "shelf"]
    assert len(shelves) == 2
    first = ground_in_depth(MotionPlan(), parse_instruction(task.instruction), task, instruction_target(task.instruction),
                            image, depth, camera_for("g1"))
    truth = _start_frame(nav, nav.goal.position)
    assert first is not None and first.grounding_method == "depth:shelf"
    assert math.hypot(first.goal_forward_m - truth[0], first.goal_left_m - truth[1]) < 0.5


@pytest.mark.parametrize("task_id", ["g1_train_straight_line_003", "g1_train_obstacle_avoidance_004"])
def test_depth_grounding_lands_near_the_true_goal(task_id):
    nav = _by_id(task_id)
    task, image, depth, _ = _seen(nav)
    plan = ground_in_depth(MotionPlan(), parse_instruction(task.instruction), task, instruction_target(task.instruction),
                           image, depth, camera_for("g1"))
    truth = _start_frame(nav, nav.goal.position)
    assert plan is not None and plan.grounding_method.startswith("depth")
    assert math.hypot(plan.goal_forward_m - truth[0], plan.goal_left_m - truth[1]) < 0.6


def test_a_stopping_spot_keeps_clear_of_what_depth_shows_and_of_its_shadow():
    wall = np.stack([np.full(40, 3.0), np.linspace(-2.0, 2.0, 40)], axis=1)  # a face 3 m ahead
    view = ViewMap(wall)
    spot = view.stop_near(np.array([3.5, 0.0]), radius_m=0.25)  # a landmark behind the face
    assert spot is not None and spot[0] < 3.0 - 0.5  # in front of it, not in the shadow behind
    assert view.hit(0.0, 0.25) == pytest.approx(3.0 - 0.25, abs=0.06)
    assert ViewMap(np.zeros((0, 2))).hit(0.0, 0.25) > 10.0


def test_a_rack_seen_only_above_a_pallet_still_keeps_the_stop_out_of_its_row():
    # Two uprights of one rack 3 m apart, 2 m to the right; depth saw the floor between and under them free.
    up = [np.stack([np.full(10, x) + np.linspace(-0.2, 0.2, 10), np.full(10, -2.0)], axis=1) for x in (4.5, 7.5)]
    racks = [Instance("blue", "shelf", (x, -2.0), x, 0.4, 2.4, 50, 1, footprint=tuple(map(tuple, u)))
             for x, u in zip((4.5, 7.5), up, strict=True)]
    view = ViewMap(np.zeros((0, 2)))
    assert view.stop_near(np.array([6.0, -2.0]), radius_m=0.3) is not None  # the open map would stop in the rack
    body = rack_body(racks[0], racks)
    spot = view.with_obstacles(body).stop_near(np.array([6.0, -2.0]), radius_m=0.3)
    assert spot is not None and abs(spot[1] + 2.0) >= 0.3 + 0.27 - 0.1  # beside the row, not between the uprights
    assert view.with_obstacles(np.zeros((0, 2))).clearance.min() == view.clearance.min()
    # A rack face-on ahead: uprights at its four corners, 2 m apart, and nothing seen between them.
    corners = tuple((x, y) for x in (5.0, 6.0) for y in (-1.0, 1.0))
    ahead = Instance("red", "shelf", (5.5, 0.0), 5.0, 2.0, 2.4, 80, 4, footprint=corners)
    spot = view.with_obstacles(rack_body(ahead, [ahead])).stop_near(np.array([5.5, 0.0]), radius_m=0.3)
    assert spot is not None and spot[0] <= 5.0 - 0.3 - 0.27 + 0.1  # in front of its face, not inside it
    far = Instance("blue", "shelf", (12.0, -2.0), 12.0, 0.4, 2.4, 50, 1, footprint=((12.0, -2.0),))
    assert rack_body(racks[0], [racks[0], far])[:, 0].max() < 5.0  # an upright beyond a rack's spacing is another rack


def test_an_obstacle_just_off_the_line_ahead_is_still_what_the_route_goes_beyond():
    box = np.stack([np.full(8, 2.7), np.linspace(-0.7, -0.1, 8)], axis=1)  # its left edge 0.1 m right of the line
    near, depth = beyond(ViewMap(box), "box")
    assert near == pytest.approx(2.75, abs=0.01) and depth == pytest.approx(0.8, abs=0.01)
    assert beyond(ViewMap(np.stack([np.full(8, 2.7), np.linspace(-1.5, -0.9, 8)], axis=1)), "box") is None


def test_no_assumed_back_stands_where_a_ray_passed_low_and_a_door_is_placed_by_its_whole_lintel():
    face = np.stack([np.full(20, 2.0), np.linspace(-0.5, 0.5, 20)], axis=1)  # a face 2 m ahead, its back behind
    closed = ViewMap(face)
    opened = ViewMap(face, low_rays=np.stack([np.arange(2.3, 3.8, 0.1), np.zeros(15)], axis=1))
    j, i = closed._cells(np.array([[3.0, 0.0]]))
    assert closed.clearance[i[0], j[0]] == 0.0 and opened.clearance[i[0], j[0]] > 0.0
    assert opened.hit(0.0, 0.25) == closed.hit(0.0, 0.25)  # the seen face itself stays
    # A doorway seen side-on: only a sliver of its lintel shows past the near jamb, so the door's whole
    # footprint places it (the sliver's middle is 0.8 m off).
    nav = _by_id("g1_val_path_following_003")
    task, image, depth, _ = _seen(nav)
    plan = ground_in_depth(MotionPlan(), parse_instruction(task.instruction), task, instruction_target(task.instruction),
                           image, depth, camera_for("g1"))
    truth = _start_frame(nav, nav.goal.position)
    assert plan is not None and math.hypot(plan.goal_forward_m - truth[0], plan.goal_left_m - truth[1]) < 0.5


def test_the_first_way_off_to_the_asked_side_is_where_its_wall_breaks():
    def wall(x0: float, x1: float, y: float) -> np.ndarray:
        return np.stack([np.arange(x0, x1, 0.05), np.full(len(np.arange(x0, x1, 0.05)), y)], axis=1)

    room = np.stack([np.linspace(2.1, 3.1, 20), np.full(20, 4.0)], axis=1)  # seen through the doorway
    left = np.concatenate([wall(0.8, 2.0, 0.7), room, wall(3.2, 6.0, 0.7), wall(0.8, 6.0, -0.8)])
    x, side_wall = ViewMap(left).opening(1.0, 5.5)
    assert x == pytest.approx(2.6, abs=0.2) and side_wall == pytest.approx(0.7, abs=0.05)
    assert ViewMap(left).opening(-1.0, 5.5) is None  # the right wall runs on unbroken
    # Out of view at first is not open; a way off still open where the view ends is turned into a little way.
    aisle = np.concatenate([wall(1.5, 3.0, -0.6), wall(0.8, 6.0, 0.9)])
    x, _ = ViewMap(aisle).opening(-1.0, 5.5)
    assert 3.0 <= x <= 3.0 + 1.3


def test_a_goal_round_the_corner_turns_where_i0_shows_the_way_off():
    from stage1_agent.grounding import ground_plan

    nav = _by_id("g1_train_path_following_001")  # "go ahead, turn left, ... the yellow marker": in a room on the left
    task, image, depth, _ = _seen(nav)
    plan = ground_plan(MotionPlan(), parse_instruction(task.instruction), task, image, depth)
    door = _start_frame(nav, nav.scene().landmark("door2").position)  # the doorway the true route takes
    assert plan.grounding_method == "corner_guess:opening" and plan.via_m is not None
    assert abs(plan.via_m[0] - door[0]) < 0.6 and plan.goal_left_m > door[1]


def test_a_blob_above_the_horizon_is_no_floor_pad():
    cam = Camera(75.0, 1.2, -12.0)
    row = int(horizon_row(cam, 224))
    img = np.full((224, 224, 3), 128, np.uint8)
    img[row + 30:row + 40, 100:124] = (217, 31, 31)  # a pad on the floor
    img[row - 40:row + 20, 20:30] = (217, 31, 31)  # a tall jamb
    assert len(sight_all(img, "red", cam)) == 2
    pads = sight_all(img, "red", cam, kind="marker")
    tall = sight_all(img, "red", cam, kind="door")
    assert len(pads) == 1 and abs(pads[0].bearing_deg) < 5.0
    assert len(tall) == 1 and tall[0].bearing_deg > 20.0


def test_a_sighting_traces_its_faces_floor_contact_column_by_column():
    cam = Camera(75.0, 1.2, -12.0)
    row = int(horizon_row(cam, 224))
    img = np.full((224, 224, 3), 128, np.uint8)
    for col in range(60, 160):  # a panel seen at a slant: its foot comes nearer toward the right
        img[row - 30:row + 10 + (col - 60) // 4, col] = (217, 31, 31)
    (s,) = sight_all(img, "red", cam, kind="shelf")
    bearings, ranges = np.array(s.contacts).T
    assert len(s.contacts) == 100 and bearings[0] > bearings[-1]  # one per column, left to right
    ahead = ranges * np.cos(np.radians(bearings))
    assert np.all(np.diff(ahead) <= 1e-2) and ahead[0] > ahead[-1] + 1.0  # the right end stands nearer
    assert min(ranges) == pytest.approx(s.range_m, rel=0.05)  # the lowest pixel is the blob's own floor range
    img[200:, 100:110] = (217, 31, 31)  # a blob cut off by the bottom border shows no floor contact
    cut = [x for x in sight_all(img, "red", cam) if x.bottom_row >= 222]
    assert cut and cut[0].range_m is None and cut[0].contacts == ()


def test_a_racks_middle_is_that_of_the_whole_row_of_structure_its_uprights_stand_in():
    from stage1_agent.perception.instances import row_extent

    along = np.array([1.0, -0.5]) / np.hypot(1.0, -0.5)  # a rack running ahead and to the right
    start = np.array([1.5, 0.8])
    line = lambda t: start[None] + np.asarray(t)[:, None] * along[None]  # noqa: E731
    uprights = np.concatenate([line(np.full(20, a)) + np.random.default_rng(0).normal(0, 0.03, (20, 2)) for a in (0.0, 2.5)])
    face = line(np.arange(-0.3, 9.0, 0.2))  # decks and goods to 9 m, then a 2 m gap, then the next rack
    far = line(np.arange(11.0, 14.0, 0.2))
    wall = np.stack([np.full(30, 6.0), np.linspace(-3, 3, 30)], axis=1)  # a wall across, not along, the row
    lo, hi = row_extent(uprights, np.concatenate([face, far, wall]))
    ends = sorted(((p - start) @ along) for p in (lo, hi))
    assert ends[0] == pytest.approx(-0.3, abs=0.1) and ends[1] == pytest.approx(8.8, abs=0.1)
    lo, hi = row_extent(uprights, uprights)  # nothing beyond the uprights: the row is what they span
    assert sorted(((p - start) @ along) for p in (lo, hi)) == pytest.approx([0.0, 2.5], abs=0.1)
    assert row_extent(uprights[:2], face) is None


def test_obstacle_points_leave_out_what_is_overhead():
    pts = np.array([[[2.0, 0.0, 0.5], [2.0, 0.0, 2.5], [2.0, 0.0, 0.0], [np.nan, np.nan, np.nan]]])
    assert obstacle_points(pts, 1.5).tolist() == [[2.0, 0.0]]


@pytest.mark.parametrize("task_id", ["g1_train_turning_002", "g1_train_turning_005", "g1_train_turning_004"])
def test_a_sweep_finds_a_turn_target_i0_does_not_show(task_id):
    from stage1_agent.explore import SWEEP_DEG, exploration, turn_to_target
    from stage1_agent.generators.sim import SimRehearsalGenerator
    from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory
    from stage1_agent.vlms.template import TemplatePrompter

    # "turn around / face the ... door behind you": 150-180 deg away, out of I_0; "the nearest pallet" 126 deg
    # round, where a farther pallet crosses the image centre first
    nav = _by_id(task_id)
    task = task_from_nav(nav, with_image=False)
    first = TemplatePrompter().build_prompt(task, "sim", MemoryView("", LongTermMemory(None), ShortTermMemory()))
    sweep = exploration(first, parse_instruction(task.instruction), task)
    assert sweep is not None and abs(sweep.motion.turn_deg) == SWEEP_DEG
    video = SimRehearsalGenerator().generate(task, sweep, seed=0)
    found = turn_to_target(task, _pixels(video), 1.0 if sweep.motion.turn_deg > 0 else -1.0, sweep.motion.turn_deg)
    truth = math.degrees(math.atan2(math.sin(nav.goal.yaw - nav.start_pose[3]), math.cos(nav.goal.yaw - nav.start_pose[3])))
    # Within the task's own yaw tolerance (15 deg): the flow's heading is read in units of the sweep's own ask,
    # so what the flow errs by per scene (benchmarks/flow_yaw_scale.py: 0.93-1.11) cancels.
    assert found is not None and abs(found[0] - truth) < 15.0
    raw = turn_to_target(task, _pixels(video), 1.0 if sweep.motion.turn_deg > 0 else -1.0)
    assert raw is not None and abs(raw[0]) < abs(found[0])  # the flow alone reads the whole sweep short here


def test_a_turn_faces_where_the_target_crossed_the_image_centre():
    from stage1_agent.evaluators.arrival import CENTRED_DEG, MIN_ASKED_TURN_DEG, facing_turn
    from stage1_agent.perception import Sighting

    def seen(bearing, area=0.01):
        return Sighting(bearing_deg=bearing, range_m=None, area_fraction=area, bottom_row=100)

    # A rack beside the aisle: its paint nears the centre at frame 6 (90 + 19 = 109 deg round), and at the
    # end its biggest blob lies far to the left, where its near end fills the frame.
    looks = [(0, 0.0, [seen(-15.0)]), (2, 30.0, []), (4, 60.0, [seen(50.0)]), (6, 90.0, [seen(19.0), seen(40.0)]),
             (8, 117.0, [seen(26.0, area=0.2), seen(-4.0, area=0.001)])]
    assert 19.0 <= CENTRED_DEG < 26.0
    desired, k = facing_turn(looks, 1.0)
    assert (round(desired), k) == (109, 6)  # the -4 deg blob at the end is too small to count
    # what was ahead at the start (or to the other side) is not what "turn left toward X" ends facing
    assert facing_turn([(0, 0.0, [seen(MIN_ASKED_TURN_DEG - 5.0)]), (2, -40.0, [seen(0.0)])], 1.0) is None
    assert facing_turn([(0, 0.0, [seen(-40.0)])], -1.0) == (-40.0, 0)
    assert facing_turn([(0, 0.0, [seen(10.0)])], 0.0) == (10.0, 0)  # no side asked
    # past half a turn on the asked side is the other side's
    assert facing_turn([(0, 0.0, [seen(-40.0)]), (8, -170.0, [seen(-30.0)])], -1.0) == (-40.0, 0)


def test_the_nearest_of_several_instances_is_ranked_by_floor_range():
    from stage1_agent.evaluators.arrival import facing_turn
    from stage1_agent.perception import Sighting

    def seen(bearing, rng):
        return Sighting(bearing_deg=bearing, range_m=rng, area_fraction=0.01, bottom_row=100)

    # a far pallet crosses the centre at -55 deg, a nearer one at -120 (seen over three frames), a third at -150
    looks = [(0, -40.0, [seen(-15.0, 9.2)]), (2, -55.0, [seen(0.0, 9.1)]), (4, -100.0, [seen(-15.0, 3.8)]),
             (6, -115.0, [seen(-5.0, 3.7), seen(-35.0, 6.0)]), (8, -130.0, [seen(10.0, 3.9)])]
    assert facing_turn(looks, -1.0) == (-55.0, 2)  # no ordinal: the one nearest the image centre
    assert facing_turn(looks, -1.0, ordinal=0) == (-120.0, 6)
    assert facing_turn(looks, -1.0, ordinal=1) == (-150.0, 6)
    assert facing_turn(looks, -1.0, ordinal=2) == (-55.0, 2)
    assert facing_turn(looks, -1.0, ordinal=5) == (-55.0, 2)  # fewer seen than the rank: the farthest


def test_cardboard_on_a_racks_deck_is_no_pallet_or_stack_of_boxes():
    from stage1_agent.perception.sighting import top_height

    cam, size = Camera(75.0, 1.2, -12.0), 224
    f = cam.focal_px(size)

    def row(height_m, ahead_m):  # image row of a point at this height and distance ahead
        return int(round(size / 2.0 - 0.5 + f * math.tan(math.atan2(cam.height_m - height_m, ahead_m) + math.radians(cam.pitch_deg))))

    img = np.full((size, size, 3), 128, np.uint8)
    brown = (150, 105, 62)
    img[row(0.7, 3.0):row(0.0, 3.0) + 1, 40:80] = brown  # a stack 0.7 m high on the floor, 3 m ahead
    img[row(1.5, 3.0):row(0.93, 3.0) + 1, 150:190] = brown  # goods on the 0.9 m deck of a rack as far
    found = sorted(sight_all(img, "cardboard", cam), key=lambda s: -s.bearing_deg)
    assert len(found) == 2 and [round(top_height(s, cam, size), 1) for s in found[:1]] == [0.7]
    assert top_height(found[1], cam, size) > 2.0
    for kind in ("box", "pallet"):
        (s,) = sight_all(img, "cardboard", cam, kind=kind)
        assert s.bearing_deg > 0  # the stack on the floor, to the left


def _pixels(video):
    """The clip as a judge sees it: frames only, no generator facts."""
    from stage1_agent.records import Video

    return Video(video.frames, video.fps, video.generator)


def test_a_goal_inside_a_known_obstacle_moves_round_it_not_back_to_the_start():
    import cv2

    from actionnav.envs.planning import OccupancyGrid
    from stage1_agent.generators.sim import _reachable

    nav = make_task_suite("g1", "train", "obstacle_avoidance")[0]
    occ = np.zeros((81, 81), np.uint8)
    occ[35:46, 45:56] = 1  # a 1 m block 0.5-1.5 m in front of a start at (0, 0)
    dist = cv2.distanceTransform(np.where(occ > 0, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * 0.1

    def known(inflate: float) -> OccupancyGrid:
        return OccupancyGrid((-4.0, -4.0), 0.1, dist.astype(np.float64), inflate)

    gx, gy = _reachable(nav, (0.0, 0.0), (1.5, 0.0), known, margin_m=0.12)  # a goal at the block's far face
    assert gx > 1.4  # round the block, past its near face (not pulled back toward the start)
    assert known(0.37).clearance_at(np.array([gx, gy])) >= 0.37
    assert _reachable(nav, (0.0, 0.0), (-2.0, 0.0), known) == (-2.0, 0.0)  # a free goal stays


def test_a_straight_instruction_may_not_turn_twelve_degrees_a_route_round_an_obstacle_may():
    from stage1_agent.evaluators.metric import STRAIGHT_TURN_MAX_DEG, turn_penalties

    straight = parse_instruction("Walk straight to the red marker and stop.")
    assert turn_penalties(straight, 8.0, 0.45) == {}
    assert turn_penalties(straight, -STRAIGHT_TURN_MAX_DEG, 0.45)["unwanted_turn"] >= 62.0  # fails adherence alone
    assert turn_penalties(parse_instruction("Go around the pallet and stop on the other side."), 100.0, 0.45) == {}
