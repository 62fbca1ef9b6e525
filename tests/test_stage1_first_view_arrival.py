"""The pixels-only judge places landmarks its clip's pixels cannot (issue 29): a corridor's or aisle's end,
furniture, a rack's middle, a doorway, an unpainted obstacle to pass are read from I_0's depth by the judge
itself, and where the clip ends from its late frames registered against I_0."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from actionnav.envs.tasks import make_task_suite
from stage1_agent.evaluators.arrival import FirstView, judge_arrival
from stage1_agent.evaluators.metric import MetricEvaluator
from stage1_agent.evaluators.registration import FirstViewRegistrar, anchored_path
from stage1_agent.generators.sim import SimRehearsalGenerator
from stage1_agent.intent import parse_instruction
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules
from stage1_agent.perception import camera_for
from stage1_agent.records import Prompt, Task, Video
from stage1_agent.tasks import first_depth, first_image, task_from_nav
from stage1_agent.vlms.template import TemplatePrompter


def _first_prompt(task: Task) -> Prompt:
    memory = MemoryView(load_rules(), LongTermMemory(None), ShortTermMemory())
    return replace(TemplatePrompter().build_prompt(task, "sim", memory), generator="sim")


@pytest.fixture(scope="module")
def aisle_end():
    """A straight walk to 'the nearest end of the aisle': no paint names it, so pixels alone cannot check it."""
    task = task_from_nav(next(t for t in make_task_suite("g1", "val", "straight_line") if "end of the aisle" in t.instruction))
    prompt = _first_prompt(task)
    clip = SimRehearsalGenerator().generate(task, prompt, seed=0)
    return task, prompt, clip


def _bare(clip: Video) -> Video:
    return Video(clip.frames, clip.fps, clip.generator)


def test_a_late_frame_registered_against_i0_is_where_the_rehearsal_was(aisle_end):
    task, _, clip = aisle_end
    reg = FirstViewRegistrar(first_image(task), first_depth(task), camera_for("g1"))
    true = np.asarray(clip.info["poses"], dtype=np.float64)  # the rehearsal's own camera path: checks only
    x0, y0, _, yaw0 = true[0]
    c, s = np.cos(-yaw0), np.sin(-yaw0)
    checked = 0
    for k in range(len(clip.frames) // 2, len(clip.frames), 4):
        pose = reg.pose(clip.frames[k])
        if pose is None:
            continue
        dx, dy = true[k, 0] - x0, true[k, 1] - y0
        assert pose[0] == pytest.approx(c * dx - s * dy, abs=0.25)
        assert pose[1] == pytest.approx(s * dx + c * dy, abs=0.25)
        checked += 1
    assert checked >= 2


def test_anchoring_corrects_a_drifting_path_but_ignores_a_registration_far_from_it(aisle_end):
    task, _, clip = aisle_end
    reg = FirstViewRegistrar(first_image(task), first_depth(task), camera_for("g1"))
    n = len(clip.frames)
    truth_end = None
    for k in range(n - 1, 0, -4):
        truth_end = reg.pose(clip.frames[k])
        if truth_end is not None:
            break
    assert truth_end is not None
    short = np.zeros((n, 4))
    short[:, 0] = np.linspace(0.0, 0.75 * truth_end[0], n)  # a floor-read path 25 % short
    fixed, k = anchored_path(short, clip.frames, reg)
    assert k is not None and fixed[-1, 0] == pytest.approx(truth_end[0], abs=0.3)
    way_off = short.copy()
    way_off[:, 1] = 5.0  # a path nowhere near what the frames show: no registration is taken from it
    assert anchored_path(way_off, clip.frames, reg)[1] is None


def test_an_aisle_end_is_verified_from_i0_depth_and_a_clip_stopping_short_is_charged(aisle_end):
    task, prompt, clip = aisle_end
    judge = MetricEvaluator()  # pixels only: the rehearsal's facts are dropped
    good = judge.evaluate(task, _bare(clip), prompt).critique
    assert "target_unverified" not in good.failure_modes and not good.blocking
    assert good.measurements["placed_from"] == "first_view_depth"
    m = prompt.motion
    cut = replace(prompt, motion=m.with_(goal_forward_m=m.goal_forward_m - 1.6, distance_m=m.distance_m - 1.6))
    short = judge.evaluate(task, _bare(SimRehearsalGenerator().generate(task, cut, seed=0)), cut).critique
    assert {"scale_mismatch_short", "route_stalled"} & set(short.failure_modes)
    assert short.measurements["arrival_miss_m"] > 0.6


def test_without_depth_or_round_a_corner_the_target_stays_unverified(aisle_end):
    task, prompt, clip = aisle_end
    intent = parse_instruction(task.instruction)
    n = len(clip.frames)
    path = np.zeros((n, 4))
    path[:, 0] = np.linspace(0.0, 3.0, n)
    photo = Task("t", task.instruction, "g1")  # a photo task: no depth camera
    assert set(judge_arrival(photo, _bare(clip), prompt, intent, path=path).modes) == {"target_unverified"}
    view = FirstView(first_image(task), first_depth(task), camera_for("g1"))
    corner = "Walk ahead, turn left, and stop at the end of the aisle."
    verdict = judge_arrival(Task("t", corner, "g1"), _bare(clip), prompt, parse_instruction(corner), path=path, first_view=view)
    assert set(verdict.modes) == {"target_unverified"}  # I_0 does not show what lies round a corner


def test_cardboard_furniture_on_a_straight_route_is_placed_from_i0_depth_not_its_nearest_cardboard():
    """'Head toward the nearest pallet' ends beside the pallet's middle; the floor contact of its nearest cardboard
    (its goods, seen from wherever the clip ends) does not place that, so the judge reads the spot from I_0."""
    nav = next(t for t in make_task_suite("g1", "train", "straight_line") if "pallet" in t.instruction)
    task = task_from_nav(nav)
    prompt = _first_prompt(task)
    clip = SimRehearsalGenerator().generate(task, prompt, seed=0)
    critique = MetricEvaluator().evaluate(task, _bare(clip), prompt).critique
    assert critique.measurements["placed_from"] == "first_view_depth"
    assert critique.measurements["goal_correction"] == pytest.approx([prompt.motion.goal_forward_m, prompt.motion.goal_left_m], abs=0.3)


def test_a_marker_named_after_an_obstacle_is_judged_where_the_plan_puts_it_on_the_way() -> None:
    from types import SimpleNamespace

    from stage1_agent.evaluators.arrival import _judge_approach
    from stage1_agent.targets import instruction_target

    target = instruction_target("Head around the chair to the blue marker.")
    assert target.passing == "chair" and target.kind == "marker"
    # The marker is seen from the start 4.8 m ahead and 1 m to the left; the clip stops on the way, 4.8 m ahead.
    rng = float(np.hypot(4.8, 1.0)) + target.standoff_m
    seen = [(0, SimpleNamespace(range_m=rng, bearing_deg=float(np.degrees(np.arctan2(1.0, 4.8)))))]
    poses = np.zeros((10, 4))
    poses[:, 0] = np.linspace(0.0, 4.8, 10)
    on_way = _judge_approach(poses, seen, 9, target, onto_way=True)
    assert not on_way.modes and on_way.measurements["arrival_miss_m"] < 0.05
    at_marker = _judge_approach(poses, seen, 9, target)  # judged at the marker itself, the same stop is 1 m off
    assert at_marker.modes and at_marker.measurements["arrival_miss_m"] > 0.9
