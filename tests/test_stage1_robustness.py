"""Judge and refinement behaviour behind the suite's robustness: turn verdicts, turn-in-place reading,
uncoloured doors, stalled routes and their sideways fix."""

from __future__ import annotations

import math

import numpy as np
import pytest

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.tasks import PLANNER_CLEARANCE
from stage1_agent.evaluators.arrival import BLOCK_AHEAD_M, judge_arrival, plan_shortfall
from stage1_agent.grounding import ground_plan
from stage1_agent.targets import instruction_target, resolve_target
from stage1_agent.intent import parse_instruction
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules
from stage1_agent.orchestrators.candidates import allowed
from stage1_agent.perception import Camera, door_colour_ahead
from stage1_agent.records import MotionPlan, Prompt, Task, Video
from stage1_agent.refinements import apply_refinement

CAM = Camera(fovy_deg=75.0, height_m=1.2, pitch_deg=-12.0)


def _row_for_range(rng: float) -> int:
    f = CAM.focal_px(224)
    return int(round(111.5 + f * math.tan(math.atan2(1.2, rng) - math.radians(12.0))))


def _turn_clip(total_deg: float, n: int = 20, blob_at_deg: float | None = None) -> Video:
    """A turn in place from 0 to total_deg; a red marker at world bearing blob_at_deg is drawn while in view."""
    yaws = np.linspace(0.0, math.radians(total_deg), n)
    f = CAM.focal_px(224)
    frames = []
    for yaw in yaws:
        img = np.full((224, 224, 3), 128, np.uint8)
        if blob_at_deg is not None:
            rel = blob_at_deg - math.degrees(yaw)
            if abs(rel) < 30.0:
                col = int(round(111.5 - f * math.tan(math.radians(rel))))
                row = _row_for_range(3.0)
                img[row - 8:row + 1, col - 5:col + 6] = (217, 31, 31)
        frames.append(img)
    return Video(np.stack(frames), 8, "sim", info={"poses": [[0.0, 0.0, 1.2, float(y)] for y in yaws]})


def test_a_turn_in_place_that_names_a_corridor_does_not_walk() -> None:
    intent = parse_instruction("Rotate right until you face the end of the corridor.")
    assert intent.kind == "turning" and not intent.moves
    assert parse_instruction("Walk down the corridor and turn left.").moves
    plan = ground_plan(MotionPlan(forward=0.0, turn_deg=-90.0), intent, Task("t", "Rotate right until you face the end of the corridor.", "g1"),
                       np.full((224, 224, 3), 128, np.uint8))
    assert (plan.goal_forward_m, plan.goal_left_m) == (0.0, 0.0)


def test_turn_target_never_seen_is_not_verified_and_not_charged_as_a_turn_error() -> None:
    task = Task("t", "Turn left toward the red marker and hold still.", "g1")
    intent = parse_instruction(task.instruction)
    unseen = judge_arrival(task, _turn_clip(90.0), Prompt("x"), intent)
    assert set(unseen.modes) == {"target_unverified"} and unseen.measurements.get("arrival_abstained")


def test_turn_ends_facing_a_seen_target_and_ignores_one_on_the_wrong_side() -> None:
    task = Task("t", "Turn left toward the red marker and hold still.", "g1")
    intent = parse_instruction(task.instruction)
    facing = judge_arrival(task, _turn_clip(100.0, blob_at_deg=100.0), Prompt("x"), intent)
    assert not facing.modes
    # A red blob only ever seen to the right of the start is not what "turn left toward" means.
    wrong_side = judge_arrival(task, _turn_clip(-20.0, blob_at_deg=-25.0), Prompt("x"), intent)
    assert "over_turn" not in wrong_side.modes and "under_turn" not in wrong_side.modes


def test_a_turn_short_of_its_target_asks_for_the_residual_on_top_of_what_it_asked() -> None:
    task = Task("t", "Turn left toward the red marker and hold still.", "g1")
    intent = parse_instruction(task.instruction)
    clip = _turn_clip(80.0, blob_at_deg=100.0)  # the clip reads 80 deg turned; the marker sits 20 deg further
    asked = Prompt("x", motion=MotionPlan(forward=0.0, turn_deg=88.0, goal_forward_m=0.0, goal_left_m=0.0))
    v = judge_arrival(task, clip, asked, intent)
    assert "under_turn" in v.modes
    # the next ask is this one's plus the residual, not the flow's heading (which reads this clip 8 deg short)
    assert v.measurements["turn_correction_deg"] == pytest.approx(108.0, abs=1.5)
    refined = apply_refinement(asked, "turn_more", intent, v.measurements)
    assert refined.motion.turn_deg == pytest.approx(108.0, abs=1.5)
    unasked = judge_arrival(task, clip, Prompt("x"), intent)  # no turn asked: the heading the pixels read
    assert unasked.measurements["turn_correction_deg"] == pytest.approx(100.0, abs=1.5)


def test_an_uncoloured_door_takes_the_paint_of_the_panel_straight_ahead() -> None:
    img = np.full((224, 224, 3), 128, np.uint8)
    row = _row_for_range(5.0)
    img[row - 50:row + 1, 100:124] = (200, 25, 25)  # a tall red panel, straight ahead
    img[row - 60:row + 1, 5:15] = (25, 40, 200)  # a blue door far to the side
    assert door_colour_ahead(img, CAM) == "red"
    target = resolve_target(instruction_target("Walk straight to the exit door and stop."), img, CAM)
    assert (target.colour, target.kind, target.face_on) == ("red", "door", True)
    assert not instruction_target("Walk to the blue door.").face_on
    intent = parse_instruction("Walk straight to the exit door and stop.")
    plan = ground_plan(MotionPlan(), intent, Task("t", "Walk straight to the exit door and stop.", "g1"), img)
    # Face-on, on the wall ahead: the route stops a solid face's standoff before it, not in the wall.
    assert plan.grounding_method == "range:door" and 4.2 < plan.goal_forward_m < 4.8
    assert door_colour_ahead(np.full((224, 224, 3), 128, np.uint8), CAM) is None


def _walk(stop_x: float, n: int = 16) -> Video:
    xs = np.linspace(0.0, stop_x, n)
    return Video(np.full((n, 224, 224, 3), 128, np.uint8), 8, "sim", info={"poses": [[float(x), 0.0, 1.2, 0.0] for x in xs]})


def test_plan_shortfall_measures_the_clip_against_its_own_plan() -> None:
    intent = parse_instruction("Walk to the red marker.")
    prompt = Prompt("x", motion=MotionPlan(goal_forward_m=5.0, goal_left_m=0.0))
    assert abs(plan_shortfall(_walk(2.0), prompt, intent) - 3.0) < 1e-6
    assert plan_shortfall(_walk(5.2), prompt, intent) == 0.0
    asked_stop = Prompt("x", motion=MotionPlan(goal_forward_m=5.0, goal_left_m=0.0, stop_distance_m=0.8))
    assert abs(plan_shortfall(_walk(4.2), asked_stop, intent)) < 1e-6
    assert plan_shortfall(_walk(2.0), prompt, parse_instruction("Turn left 90 degrees")) is None


def test_stalled_route_is_named_and_only_rerouting_edits_address_it() -> None:
    from stage1_agent.evaluators.metric import OracleMetricEvaluator  # a stall is read from the camera path

    task = Task("t", "Walk to the red marker and stop.", "g1")
    prompt = Prompt("x", generator="sim", motion=MotionPlan(goal_forward_m=5.0, goal_left_m=0.0))
    ev = OracleMetricEvaluator().evaluate(task, _walk(2.0), prompt)
    assert "route_stalled" in ev.critique.failure_modes
    assert "target_not_seen" not in ev.critique.failure_modes and "scale_mismatch_short" not in ev.critique.failure_modes
    memory = MemoryView(load_rules(), LongTermMemory(None), ShortTermMemory())
    keys = [r.key for r in allowed(task, prompt, "PA", memory, parse_instruction(task.instruction)) if "route_stalled" in r.modes]
    # First go round what stopped it, then keep wider of everything (a tracked route cuts its corners)
    assert keys == ["route_around", "wide_berth", "shift_goal_left", "shift_goal_right"]
    wide = apply_refinement(prompt, "wide_berth", parse_instruction(task.instruction))
    assert wide.motion.clearance_m is not None and wide.motion.clearance_m > PLANNER_CLEARANCE
    radius = get_embodiment("g1").radius
    assert ev.critique.measurements["blocked_at"] == pytest.approx([2.0 + radius + BLOCK_AHEAD_M, 0.0], abs=1e-3)
    left = apply_refinement(prompt, "shift_goal_left", parse_instruction(task.instruction))
    assert left.motion.goal_left_m > 0.0 and abs(math.hypot(left.motion.goal_forward_m, left.motion.goal_left_m) - 5.0) < 0.1
    # A clip that reached its plan but missed the landmark is a scale problem, not a stall.
    reached = OracleMetricEvaluator().evaluate(task, _walk(5.0), prompt)
    assert "route_stalled" not in reached.critique.failure_modes


def test_a_stall_toward_a_target_the_pixels_cannot_check_is_still_a_stall() -> None:
    from stage1_agent.evaluators.metric import OracleMetricEvaluator

    task = Task("t", "Walk ahead, turn left, and stop at the nearest bed.", "g1")  # a bed: no paint to check
    prompt = Prompt("x", generator="sim", motion=MotionPlan(goal_forward_m=5.0, goal_left_m=0.0))
    stalled = OracleMetricEvaluator().evaluate(task, _walk(2.0), prompt).critique
    assert {"route_stalled", "target_unverified"} <= set(stalled.failure_modes)
    assert "blocked_at" in stalled.measurements  # ... so route_around has a place to go round
    # Up to its plan's goal, or short of it by no more than the floor's flow misreads a true walk, the route is
    # only unverified: nothing the pixels see is wrong with it.
    for end in (5.0, 3.5):
        reached = OracleMetricEvaluator().evaluate(task, _walk(end), prompt).critique
        assert "route_stalled" not in reached.failure_modes and "target_unverified" in reached.failure_modes


def test_a_second_sideways_shift_lands_on_the_other_side_of_the_original_goal() -> None:
    intent = parse_instruction("Walk around the pallet and stop on the other side.")
    prompt = Prompt("x", motion=MotionPlan(goal_forward_m=5.0, goal_left_m=0.0))
    left = apply_refinement(prompt, "shift_goal_left", intent)
    right = apply_refinement(left, "shift_goal_right", intent)
    assert left.motion.goal_left_m > 0.3 and right.motion.goal_left_m < -0.3
    assert right.edits == ("shift_goal_left", "shift_goal_right")


def test_stop_earlier_first_steps_back_from_the_goal_itself_and_repeats() -> None:
    intent = parse_instruction("Walk straight to the exit door and stop.")
    prompt = Prompt("x", motion=MotionPlan(goal_forward_m=5.0, goal_left_m=0.0))
    once = apply_refinement(prompt, "stop_earlier", intent)
    twice = apply_refinement(once, "stop_earlier", intent)
    assert once.motion.stop_distance_m < 0.6 - 0.2  # inside the arrival tolerance: still at the landmark
    assert twice.motion.stop_distance_m > once.motion.stop_distance_m


def test_a_route_to_a_rack_or_a_doorway_is_not_verified_from_pixels_but_a_marker_is() -> None:
    for words in ("Walk straight to the blue shelf.", "Walk directly to the green door."):
        verdict = judge_arrival(Task("t", words, "g1"), _walk(3.0), Prompt("x"), parse_instruction(words))
        assert set(verdict.modes) == {"target_unverified"}, words
    marker = "Walk straight to the red marker."
    assert "target_unverified" not in judge_arrival(Task("t", marker, "g1"), _walk(3.0), Prompt("x"),
                                                    parse_instruction(marker)).modes


def test_an_instruction_without_a_landmark_is_not_charged_an_unverifiable_target() -> None:
    for words in ("Walk forward three meters and stop.", "Do not move.", "Turn left and walk forward."):
        verdict = judge_arrival(Task("t", words, "g1"), _walk(3.0), Prompt("x"), parse_instruction(words))
        assert verdict.modes == {} and "no landmark named" in verdict.note, words


@pytest.mark.parametrize(("instruction", "turns", "moves", "kind", "beyond", "ordinal"), [
    ("Make your way to the yellow shelf; you'll have to take a left.", [1], True, "shelf", False, None),
    ("Go forward, then hang a left and stop at the green marker.", [1], True, "marker", False, None),
    ("Take a right, then walk to the nearest bed.", [-1], True, "bed", False, 0),
    ("Walk ahead, make a right turn and stop at the blue door.", [-1], True, "door", False, None),
    ("Turn to the right and look at the orange door.", [-1], False, "door", False, None),
    ("Look behind you at the red marker.", [], False, "marker", False, None),
    ("Go around the crate and stop behind it.", [], True, "box", True, None),
    ("Circle around the cart on its left side and halt past it.", [], True, "cart", True, None),
    ("Steer clear of the boxes and continue beyond them, then stop.", [], True, "box", True, None),
    ("Go to the pallet that is closest.", [], True, "pallet", False, 0),
    ("Walk past the pallet to the red marker.", [], True, "marker", False, None),
    ("Proceed ahead, take a left, then another left, and stop at the nearest bed.", [1, 1], True, "bed", False, 0),
    ("Make your way directly to the blue door.", [], True, "door", False, None),
    ("Turn round and look at the green door.", [], False, "door", False, None),
    ("Without moving, rotate to your left until the blue shelf is in view.", [1], False, "shelf", False, None),
    ("Look to your right at the blue door.", [], False, "door", False, None),
    ("Turn round until you see the nearest green door straight ahead.", [], False, "door", False, 0),
    ("Fly ahead, swing right and stop at the blue door.", [-1], True, "door", False, None),
    ("Swing left around the corner and fly to the red marker.", [1], True, "marker", False, None),
])
def test_other_wordings_read_the_same_route(instruction: str, turns: list[int], moves: bool, kind: str,
                                            beyond: bool, ordinal: int | None) -> None:
    from stage1_agent.targets import named_turns

    intent, target = parse_instruction(instruction), instruction_target(instruction)
    assert named_turns(instruction) == turns
    assert intent.understood and intent.moves == moves
    assert (target.kind, target.beyond, target.ordinal) == (kind, beyond, ordinal)
    if not moves:  # a turn in place: the side, or turning round for what is behind
        assert intent.turn_sign and (intent.turn_deg == 180.0 or not turns or intent.turn_sign == turns[0])
        assert intent.turn_sign == (-1 if "right" in instruction else 1)
    if "crate" in instruction or "clear of" in instruction or "past it" in instruction:
        assert intent.avoid


def test_swinging_round_an_obstacle_is_still_a_passing_side() -> None:
    intent = parse_instruction("Swing left around the cart and stop on the other side.")
    assert intent.pass_side == 1 and intent.turn_sign == 0 and intent.avoid
