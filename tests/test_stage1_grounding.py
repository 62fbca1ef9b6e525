"""Grounded imagination: landmark sighting from one image, plan geometry, measured refinements, calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stage1_agent.grounding import NOMINAL_RANGE_M, ground_plan
from stage1_agent.targets import instruction_target, route_side
from stage1_agent.intent import parse_instruction
from stage1_agent.memory import LongTermMemory
from stage1_agent.perception import Camera, sight
from stage1_agent.priming import PrimingPolicy, calibrate_from_memory, calibration_scope
from stage1_agent.records import MotionPlan, Prompt, Task, TaskOutcome
from stage1_agent.refinements import apply_refinement

CAM = Camera(fovy_deg=75.0, height_m=1.2, pitch_deg=-12.0)


def _row_for_range(rng: float) -> int:
    """The image row (224 px) where a floor point `rng` m ahead appears."""
    f = CAM.focal_px(224)
    return int(round(111.5 + f * math.tan(math.atan2(1.2, rng) - math.radians(12.0))))


def _image_with_blob(col: int, bottom: int, colour=(217, 31, 31), height: int = 9) -> np.ndarray:
    img = np.full((224, 224, 3), 128, np.uint8)
    img[bottom - height + 1:bottom + 1, col - 5:col + 6] = colour
    return img


def test_sight_bearing_and_flat_ground_range() -> None:
    want = 3.0  # m: the row where a floor point 3 m ahead appears
    row = _row_for_range(want)
    s = sight(_image_with_blob(40, row), "red", CAM)
    assert s is not None and s.bearing_deg > 20.0  # blob left of centre -> positive bearing
    assert abs(s.range_m * math.cos(math.radians(s.bearing_deg)) - want) < 0.25
    assert sight(_image_with_blob(40, row), "blue", CAM) is None
    assert sight(_image_with_blob(112, 223), "red", CAM).range_m is None  # cut off: no floor contact


def test_instruction_target_is_the_last_coloured_landmark() -> None:
    t = instruction_target("Walk past the blue door and turn right, then stop at the yellow marker.")
    assert (t.colour, t.kind) == ("yellow", "marker")
    assert instruction_target("Head toward the nearest pallet.").colour is None


def test_ground_plan_uses_the_sighting_or_says_it_guessed() -> None:
    task = Task("t", "Walk straight to the red marker and stop.", "g1")
    intent = parse_instruction(task.instruction)
    row = _row_for_range(3.0)
    plan = ground_plan(MotionPlan(), intent, task, _image_with_blob(112, row))
    assert plan.target == "red marker" and 3.0 < plan.goal_forward_m < 3.8 and abs(plan.goal_left_m) < 0.3
    blind = ground_plan(MotionPlan(), intent, task, np.full((224, 224, 3), 128, np.uint8))
    assert blind.goal_forward_m == NOMINAL_RANGE_M and "not located" in blind.grounding


def test_measured_refinement_moves_the_goal_to_the_relocated_landmark() -> None:
    prompt = Prompt("x", motion=MotionPlan(goal_forward_m=2.0, goal_left_m=0.0))
    intent = parse_instruction("Walk to the red marker.")
    blind = apply_refinement(prompt, "longer_path", intent)
    assert blind.motion.goal_forward_m == 2.7
    measured = apply_refinement(prompt, "longer_path", intent, {"goal_correction": [3.4, 0.5]})
    assert (measured.motion.goal_forward_m, measured.motion.goal_left_m) == (3.4, 0.5)
    assert measured.edits == ("longer_path",)


def test_memory_calibration_scales_later_first_estimates() -> None:
    memory = LongTermMemory(None)
    scope = calibration_scope("g1", "straight_line", "range:marker")
    for _ in range(3):
        memory.record_calibration(scope, "distance", 1.25)
    task = Task("t", "Walk to the red marker.", "g1", category="straight_line")
    prompt = Prompt("x", motion=MotionPlan(goal_forward_m=4.0, goal_left_m=0.0, distance_m=4.0, grounding_method="range:marker"))
    out = calibrate_from_memory(prompt, task, memory, PrimingPolicy())
    assert abs(out.motion.goal_forward_m - 5.0) < 1e-6 and "memory" in out.motion.grounding
    fresh = calibrate_from_memory(prompt, task, LongTermMemory(None), PrimingPolicy())
    assert fresh.motion.goal_forward_m == 4.0


def test_calibration_is_keyed_by_grounding_method() -> None:
    """A correction learned for floor-range sightings never touches a nominal guess (and vice versa)."""
    memory = LongTermMemory(None)
    for _ in range(4):
        memory.record_calibration(calibration_scope("g1", "straight_line", "range:shelf"), "distance", 0.7)
    task = Task("t", "Head toward the nearest pallet.", "g1", category="straight_line")
    nominal = Prompt("x", motion=MotionPlan(goal_forward_m=4.0, goal_left_m=0.0, grounding_method="nominal"))
    assert calibrate_from_memory(nominal, task, memory, PrimingPolicy()).motion == nominal.motion
    seen = Prompt("x", motion=MotionPlan(goal_forward_m=4.0, goal_left_m=0.0, grounding_method="range:shelf"))
    assert abs(calibrate_from_memory(seen, task, memory, PrimingPolicy()).motion.goal_forward_m - 2.8) < 1e-6


def test_inconsistent_calibration_is_not_applied() -> None:
    """Estimates that erred both ways (pooled factor ~1 but large spread) leave the first attempt alone."""
    memory = LongTermMemory(None)
    scope = calibration_scope("g1", "obstacle_avoidance", "nominal")
    for ratio in (0.5, 1.6, 0.6, 1.5, 0.55):
        memory.record_calibration(scope, "distance", ratio)
    _, n, spread = memory.calibration_stats(scope, "distance")
    assert n == 5 and spread > PrimingPolicy().max_calibration_spread
    task = Task("t", "Go past the pallet and stop on the other side.", "g1", category="obstacle_avoidance")
    prompt = Prompt("x", motion=MotionPlan(goal_forward_m=4.0, goal_left_m=0.0, grounding_method="nominal"))
    assert calibrate_from_memory(prompt, task, memory, PrimingPolicy()).motion == prompt.motion


def test_calibration_pulled_by_one_outlier_is_not_applied() -> None:
    """One task that needed a big correction among tasks accepted at their estimate is no systematic bias:
    the pooled factor clears the size and spread limits, but most tasks needed nothing, so it is not applied;
    once most tasks needed the same correction it is."""
    memory = LongTermMemory(None)
    scope = calibration_scope("g1", "turning", "turn_instruction:90")
    for ratio in (0.55, 1.0, 1.0):
        memory.record_calibration(scope, "turn", ratio)
    factor, n, spread = memory.calibration_stats(scope, "turn")
    policy = PrimingPolicy()
    assert n == 3 and abs(factor - 1.0) > policy.min_calibration_change and spread <= policy.max_guess_spread
    task = Task("t", "Stay in place and turn right to look at the nearest pallet.", "g1", category="turning")
    prompt = Prompt("x", motion=MotionPlan(forward=0.0, turn_deg=-90.0, goal_forward_m=0.0, goal_left_m=0.0,
                                           grounding_method="turn_instruction:90"))
    assert calibrate_from_memory(prompt, task, memory, policy).motion == prompt.motion
    for ratio in (0.8, 0.75, 0.8):
        memory.record_calibration(scope, "turn", ratio)
    assert calibrate_from_memory(prompt, task, memory, policy).motion.turn_deg > -90.0


def test_route_size_edits_are_never_primed() -> None:
    """Task-specific geometric corrections (sized by one clip's measurement) do not carry to other tasks."""
    from stage1_agent.priming import prime_from_memory

    memory = LongTermMemory(None)
    for _ in range(4):
        memory.record_task(TaskOutcome(embodiment="g1", kind="straight_line", generator="sim", passed=True,
                           accepted_edits=("shorter_path",), tried_edits=("shorter_path",), negative="",
                           first_modes=("scale_mismatch_long",), fix_outcomes=(("shorter_path", "scale_mismatch_long", True),)))
    task = Task("t", "Walk to the red marker.", "g1", category="straight_line")
    prompt = Prompt("x", generator="sim", motion=MotionPlan(goal_forward_m=4.0, goal_left_m=0.0))
    primed, keys = prime_from_memory(prompt, task, memory, PrimingPolicy())
    assert "shorter_path" not in keys and primed.motion.goal_forward_m == 4.0


def test_lighting_robust_colour_match_finds_a_shadowed_orange_as_orange() -> None:
    """Orange paint in shadow with grey ambient light (desaturated, dark) is still orange, never yellow
    or red; lit cardboard brown (same hue family, duller) is not orange."""
    row = _row_for_range(3.0)
    shadowed = tuple(int(round(255 * (0.35 * c + 0.08))) for c in (0.95, 0.5, 0.1))
    s = sight(_image_with_blob(112, row, shadowed), "orange", CAM)
    assert s is not None and abs(s.range_m - 3.0) < 0.3
    assert sight(_image_with_blob(112, row, shadowed), "yellow", CAM) is None
    assert sight(_image_with_blob(112, row, shadowed), "red", CAM) is None
    dim_yellow = tuple(int(round(255 * 0.35 * c)) for c in (0.95, 0.85, 0.1))
    assert sight(_image_with_blob(112, row, dim_yellow), "yellow", CAM) is not None
    assert sight(_image_with_blob(112, row, dim_yellow), "orange", CAM) is None
    cardboard = (111, 83, 54)
    assert sight(_image_with_blob(112, row, cardboard), "orange", CAM) is None
    assert sight(_image_with_blob(112, row, cardboard), "cardboard", CAM) is not None


def test_unpainted_obstacle_is_grounded_and_the_route_ends_beyond_it() -> None:
    from stage1_agent.perception.aim import BEYOND_M, obstacle_depth

    task = Task("t", "Walk around the pallet and stop on the other side.", "g1")
    target = instruction_target(task.instruction)
    assert (target.kind, target.look, target.beyond) == ("pallet", "cardboard", True)
    plan = ground_plan(MotionPlan(), parse_instruction(task.instruction), task, _image_with_blob(112, _row_for_range(2.0), (111, 83, 54)))
    want = 2.0 + obstacle_depth("pallet") + 0.5 * sum(BEYOND_M)
    assert abs(plan.goal_forward_m - want) < 0.35 and plan.grounding_method == "beyond:pallet"
    assert instruction_target("Head toward the nearest pallet.").beyond is False


def _approach_clip(stop_x: float, face_x: float = 3.0, n: int = 24, stop_y: float = 0.0):
    """Frames of a straight walk from x=0 to stop_x past a brown block whose near face is at face_x (ending
    `stop_y` to the side: the path bends out over its second half, the frames stay the same)."""
    from stage1_agent.records import Video

    xs = np.linspace(0.0, stop_x, n)
    frames = []
    for x in xs:
        img = np.full((224, 224, 3), 128, np.uint8)
        if face_x - x >= 1.0:  # in view (and with a floor contact) until the robot is nearly level with it
            row = _row_for_range(face_x - x)
            img[max(0, row - 30):row + 1, 92:133] = (111, 83, 54)
        frames.append(img)
    side = np.clip(np.linspace(-1.0, 1.0, n), 0.0, None) * stop_y
    poses = [[float(x), float(y), 1.2, 0.0] for x, y in zip(xs, side, strict=True)]
    return Video(np.stack(frames), 8, "sim", info={"poses": poses})


def test_arrival_judge_checks_stopping_beyond_an_unpainted_obstacle() -> None:
    from stage1_agent.evaluators.arrival import judge_arrival
    from stage1_agent.perception.aim import BEYOND_M, obstacle_depth

    task = Task("t", "Walk around the pallet and stop on the other side.", "g1")
    intent = parse_instruction(task.instruction)
    goal_x = 3.0 + obstacle_depth("pallet") + 0.5 * sum(BEYOND_M)
    good = judge_arrival(task, _approach_clip(goal_x), Prompt("x"), intent)
    assert not good.modes
    short = judge_arrival(task, _approach_clip(2.5), Prompt("x"), intent)
    assert "scale_mismatch_short" in short.modes
    far = 3.0 + obstacle_depth("pallet")  # the fix the loop will apply: into the stretch past the far face
    assert far + BEYOND_M[0] - 0.8 < short.measurements["goal_correction"][0] < far + BEYOND_M[0] + 0.2
    assert not judge_arrival(task, _approach_clip(far + BEYOND_M[1] - 0.1), Prompt("x"), intent).modes  # anywhere in it
    long = judge_arrival(task, _approach_clip(goal_x + 1.5), Prompt("x"), intent)
    assert "scale_mismatch_long" in long.modes
    # A route round the obstacle ends off the line past it: half a metre aside is still the other side...
    assert not judge_arrival(task, _approach_clip(goal_x, stop_y=0.6), Prompt("x"), intent).modes
    # ... two metres aside is not (the miss counts only the part beyond the side tolerance).
    aside = judge_arrival(task, _approach_clip(goal_x, stop_y=2.0), Prompt("x"), intent)
    assert aside.modes and 1.0 < aside.measurements["arrival_miss_m"] < 1.4


def test_a_stated_distance_past_the_obstacle_is_read_in_many_wordings() -> None:
    from stage1_agent.targets import stated_past_m

    said = {
        "Go past the pallet and stop about 2 m beyond it.": 2.0,
        "Avoid the chair and walk on about 1.5 m beyond it, then stop.": 1.5,
        "Walk around the cart and halt once you are roughly two and a half metres past it.": 2.5,
        "Steer clear of the crate and stop some 2.5 metres on its far side.": 2.5,
        "Go around the table and stop 2m behind it.": 2.0,
        "Pass the bed and stop a metre and a half after it.": 1.5,
        "Go round the pallet, then stop half a metre beyond it.": 0.5,
        "Walk past the boxes and stop a couple of meters past them.": 2.0,
        "Head past the chair and stop six feet beyond it.": 6 * 0.3048,
        "Walk 3 m forward, go around the pallet and stop on the other side.": None,  # not a distance past it
        "Go past the pallet and stop on the other side.": None,
    }
    assert {k: stated_past_m(k) for k in said} == pytest.approx(said)
    t = instruction_target("Avoid the stack of boxes and move on about 1.5 m beyond it, then stop.")
    assert (t.kind, t.beyond, t.past_m) == ("box", True, 1.5)
    assert instruction_target("Go past the pallet and stop on the other side.").past_m is None


def test_the_words_distance_sets_the_goal_past_the_obstacle_and_the_judge_holds_to_it() -> None:
    from stage1_agent.evaluators.arrival import STATED_TOL_M, judge_arrival
    from stage1_agent.perception.aim import BEYOND_M, obstacle_depth

    for past in (1.5, 2.5):
        task = Task("t", f"Walk around the pallet and stop about {past:g} m beyond it.", "g1")
        intent = parse_instruction(task.instruction)
        plan = ground_plan(MotionPlan(), intent, task, _image_with_blob(112, _row_for_range(2.0), (111, 83, 54)))
        assert abs(plan.goal_forward_m - (2.0 + obstacle_depth("pallet") + past)) < 0.35
        far = 3.0 + obstacle_depth("pallet")
        assert not judge_arrival(task, _approach_clip(far + past), Prompt("x"), intent).modes
        # Elsewhere in the stretch a route with no stated distance may end in is now a miss.
        other = far + (BEYOND_M[1] if past < 2.0 else BEYOND_M[0])
        assert abs(other - far - past) > STATED_TOL_M
        assert judge_arrival(task, _approach_clip(other), Prompt("x"), intent).modes


def test_route_ends_at_the_last_landmark_named_even_one_no_colour_finds() -> None:
    t = instruction_target("Move past the red door, turn left and head to the nearest table.")
    assert (t.colour, t.kind, t.look) == (None, "table", None)
    t = instruction_target("Move past the first orange shelf, turn left and move to the second orange shelf.")
    assert (t.colour, t.kind) == ("orange", "shelf")
    assert (route_side("Walk ahead, turn right and then turn right, and stop at the door."),
            route_side("Follow the path: turn right and then turn left."),
            route_side("Walk straight to the red marker.")) == (-1, 0, 0)


def test_a_sighting_against_every_instructed_turn_is_another_landmark() -> None:
    task = Task("t", "Move to the red shelf; you will need to turn left.", "g1")
    intent = parse_instruction(task.instruction)
    row = _row_for_range(3.0)
    tall = row - 40  # a rack rises above the horizon; a blob that does not is no shelf
    right = ground_plan(MotionPlan(), intent, task, _image_with_blob(190, row, height=tall))
    assert right.grounding_method == "corner_guess" and right.goal_left_m > 0 and "against the instructed turns" in right.grounding
    assert "against" not in ground_plan(MotionPlan(), intent, task, _image_with_blob(190, row)).grounding  # not a shelf at all
    left = ground_plan(MotionPlan(), intent, task, _image_with_blob(40, row, height=tall))
    assert left.grounding_method == "range:shelf" and left.goal_left_m > 0
    u_task = Task("u", "Walk ahead, turn right and then turn right, and stop at the orange door.", "g1")
    u = ground_plan(MotionPlan(), parse_instruction(u_task.instruction), u_task, np.full((224, 224, 3), 128, np.uint8))
    assert u.grounding_method == "u_turn_guess" and u.goal_left_m < -4.0 and u.goal_forward_m < 2.0


def test_the_side_a_route_passes_its_obstacle_on_is_read_from_the_words() -> None:
    from stage1_agent.intent import pass_side

    left = ["Go around the pallet on the left to the red marker.", "Walk forward, steer left around the cart.",
            "Pass to the left of the chair and stop beyond it.", "Keep the stack of boxes on your right and walk past it.",
            "Go left around the table, then stop."]
    right = ["Go around the pallet on the right and stop on the other side.", "Take the right side of the pallet.",
             "Walk around the boxes, keeping them on your left."]
    assert [pass_side(s) for s in left] == [1] * len(left)
    assert [pass_side(s) for s in right] == [-1] * len(right)
    assert [pass_side(s) for s in ("Head past the table and stop on the other side.", "Turn left and go to the red marker.",
                                   "Go around the pallet on the left, keeping it on your left.")] == [0, 0, 0]
    steer = parse_instruction("Walk forward, steer right around the pallet and stop on the other side.")
    assert (steer.pass_side, steer.turn_sign, steer.avoid) == (-1, 0, True)  # a passing side, not a turn
    assert parse_instruction("Turn left and walk to the door.").pass_side == 0


def test_a_route_kept_to_one_side_fences_off_the_other() -> None:
    from stage1_agent.generators.sim import BLOCK_RADIUS_M, FENCE_M, side_fence
    from stage1_agent.refinements import BY_KEY

    plan = MotionPlan(goal_forward_m=5.0, goal_left_m=0.0, pass_side=1, passing_m=(2.5, 0.1))
    fence = np.array(side_fence(plan))
    assert np.allclose(fence[:, 0], 2.5)  # across the way, at the obstacle
    assert fence[:, 1].max() <= 0.1 - BLOCK_RADIUS_M + 1e-9 and fence[:, 1].min() <= 0.1 - FENCE_M + 0.2  # its right side
    assert side_fence(plan.with_(pass_side=0)) == () and side_fence(plan.with_(passing_m=None)) == ()
    # A plan the grounding left without a side gets one from the refinement the judge's wrong_side asks for.
    intent = parse_instruction("Go around the cart on the right and stop on the other side.")
    keep = BY_KEY["keep_side"]
    bare = Prompt("x", motion=MotionPlan(goal_forward_m=4.0, goal_left_m=0.0))
    task = Task("t", "Go around the cart on the right and stop on the other side.", "g1")
    assert keep.applicable(bare, task, intent)
    kept = apply_refinement(bare, "keep_side", intent)
    assert (kept.motion.pass_side, kept.motion.passing_m) == (-1, (2.0, 0.0))
    assert not keep.applicable(kept, task, intent)
    assert not keep.applicable(bare, task, parse_instruction("Go past the cart and stop on the other side."))


def test_the_judge_fails_a_route_round_the_side_the_words_rule_out() -> None:
    from stage1_agent.evaluators.arrival import passing_side

    xs = np.linspace(0.0, 5.0, 30)
    swing = 0.8 * np.sin(np.pi * xs / 5.0)  # out to the left and back onto the line past the obstacle
    path = np.column_stack([xs, swing, np.zeros_like(xs), np.zeros_like(xs)])
    assert passing_side(path, 1)[0] == {}
    modes, m = passing_side(path, -1)
    assert "wrong_side" in modes and m["side_swing_m"] == pytest.approx([0.0, 0.8], abs=0.01)
    assert passing_side(path, 0) == ({}, {})
    wobble = np.column_stack([xs, 0.2 * np.sin(3 * xs), np.zeros_like(xs), np.zeros_like(xs)])
    assert passing_side(wobble, -1)[0] == {}  # a path that never swings out says nothing of the side
