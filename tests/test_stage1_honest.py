"""The offline Stage I world sees only what a real system could: I_0 and the prompt (issue: honest offline)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from actionnav.envs.first_view import first_view_grid, first_view_points
from actionnav.envs.planning import box_distance
from actionnav.envs.scenes import Box
from actionnav.envs.tasks import NavTask, make_task_suite
from stage1_agent.evaluators.metric import MetricEvaluator, OracleMetricEvaluator
from stage1_agent.generators.sim import UNGROUNDED, OracleGoalRehearsalGenerator, SimRehearsalGenerator
from stage1_agent.loop import ImaginationLoop
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules
from stage1_agent.orchestrators.rule import RuleOrchestrator
from stage1_agent.records import MotionPlan, Prompt, Task, Video
from stage1_agent.tasks import task_from_nav
from stage1_agent.vlms.template import TemplatePrompter


@dataclass(frozen=True)
class SceneWithBox(NavTask):
    """A task whose scene has one more solid box (the world changed where I_0 cannot see)."""

    extra: Box | None = None

    def scene(self):
        base = super().scene()
        return replace(base, boxes=base.boxes + ((self.extra,) if self.extra else ()))


def _beside(task: NavTask, distance: float = 1.1) -> Box:
    """A crate at the robot's left, outside its field of view (75 deg wide)."""
    x, y, _, yaw = task.start_pose
    side = yaw + math.pi / 2
    return Box("unseen", "crate", (x + distance * math.cos(side), y + distance * math.sin(side), 0.5), (0.3, 0.3, 0.5))


@pytest.fixture(scope="module")
def g1_task() -> NavTask:
    return make_task_suite("g1", "val")[20]  # an obstacle task: something in view


def test_first_view_points_lie_on_real_surfaces_in_view(g1_task):
    from actionnav.envs.first_view import first_view

    view = first_view(g1_task)
    np.testing.assert_array_equal(view.points, first_view_points(g1_task))
    seen = view.points[: view.faces]  # the visible faces come first, their shadows after
    assert len(seen) > 1000
    assert np.median(box_distance(g1_task.scene(), seen)) < 0.05  # on walls and obstacles, not in free space
    x, y, _, yaw = g1_task.start_pose
    bearing = np.degrees(np.arctan2(seen[:, 1] - y, seen[:, 0] - x) - yaw)
    bearing = (bearing + 180) % 360 - 180
    assert np.abs(bearing).max() < 60  # nothing from outside the field of view (75 deg vertical, square image)


def test_an_unseen_obstacle_does_not_change_the_plan(g1_task):
    from actionnav.envs.embodiments import get_embodiment
    from actionnav.envs.expert import ExpertParams, plan_task_route

    changed = SceneWithBox(**{**g1_task.__dict__, "extra": _beside(g1_task)})
    assert box_distance(changed.scene(), np.array(changed.extra.center[:2])) == 0.0  # really in the world
    emb = get_embodiment("g1")
    routes = []
    for task in (g1_task, changed):
        points = first_view_points(task)
        known = lambda inflate, t=task, p=points: first_view_grid(t, inflate, points=p)  # noqa: E731
        routes.append(plan_task_route(task, emb, ExpertParams(), known)[0])
    np.testing.assert_array_equal(routes[0], routes[1])
    # The oracle planner does see it, so the check above is not vacuous: its route changes.
    oracle = [plan_task_route(task, emb, ExpertParams())[0] for task in (g1_task, changed)]
    assert oracle[0].shape != oracle[1].shape or not np.allclose(oracle[0], oracle[1])


def _first_prompt(task: Task, generator: str) -> Prompt:
    memory = MemoryView(load_rules(), LongTermMemory(None), ShortTermMemory())
    return replace(TemplatePrompter().build_prompt(task, generator, memory), generator=generator)


def test_moving_the_true_goal_does_not_change_a_non_oracle_clip(g1_task):
    moved = replace(g1_task, goal=replace(g1_task.goal, position=(g1_task.goal.position[0] + 2.0, g1_task.goal.position[1] - 1.5)))
    clips = []
    for nav in (g1_task, moved):
        task = task_from_nav(nav)
        clips.append(SimRehearsalGenerator().generate(task, _first_prompt(task, "sim"), seed=0))
    np.testing.assert_array_equal(clips[0].frames, clips[1].frames)
    np.testing.assert_array_equal(clips[0].commands, clips[1].commands)
    # The privileged generator follows the true goal, so the same move changes its clip.
    oracle = [OracleGoalRehearsalGenerator().generate(task_from_nav(n), Prompt(""), seed=0) for n in (g1_task, moved)]
    assert oracle[0].commands.shape != oracle[1].commands.shape or not np.array_equal(oracle[0].commands, oracle[1].commands)


def test_the_rehearsal_turns_to_the_plan_s_end_heading_and_passes_its_via_point(g1_task):
    """A corner look's plan: walk ahead, then turn in place to the heading it asks; a route through `via_m`."""
    task = task_from_nav(g1_task)
    plan = MotionPlan(goal_forward_m=1.0, goal_left_m=0.0, distance_m=1.0, turn_deg=90.0, turn_phase="end", end_heading_deg=90.0)
    clip = SimRehearsalGenerator().generate(task, Prompt("walk and look left", motion=plan, generator="sim"), seed=0)
    poses = np.asarray(clip.info["poses"])
    turned = math.degrees(math.remainder(poses[-1, 3] - poses[0, 3], 2 * math.pi))
    assert turned == pytest.approx(90.0, abs=6.0)
    via = MotionPlan(goal_forward_m=2.0, goal_left_m=0.0, distance_m=2.0, via_m=(1.0, 0.8))
    clip = SimRehearsalGenerator().generate(task, Prompt("walk", motion=via, generator="sim"), seed=0)
    x, y, _, yaw = g1_task.start_pose
    point = np.array([x + math.cos(yaw) - 0.8 * math.sin(yaw), y + math.sin(yaw) + 0.8 * math.cos(yaw)])
    assert clip.info["planner"]["via_xy"] == pytest.approx(list(point))
    assert np.linalg.norm(np.asarray(clip.info["poses"])[:, :2] - point, axis=1).min() < 0.25


class _PlainPrompter:
    """A VLM-like prompter that writes words and no goal offset."""

    name = "plain"

    def build_prompt(self, task, generator, memory):
        return Prompt("walk ahead and stop", motion=MotionPlan(), generator=generator)


def test_an_ungrounded_plan_fails_the_attempt_and_never_uses_the_true_goal(g1_task):
    task = task_from_nav(g1_task)
    loop = ImaginationLoop({"sim": SimRehearsalGenerator()}, _PlainPrompter(), MetricEvaluator(), RuleOrchestrator(),
                           rules=load_rules())
    result = loop.run(task)
    assert not result.passed and result.best_video is None and result.stopped.startswith(UNGROUNDED)
    assert result.iterations[0].critique.failure_modes == [UNGROUNDED]


def test_vlm_prompters_ground_a_plan_without_a_goal_in_i0(g1_task):
    from stage1_agent.grounding import ground_missing_goal

    task = task_from_nav(g1_task)
    plan = ground_missing_goal(MotionPlan(), task)
    assert plan.goal_forward_m is not None and plan.goal_left_m is not None and "the VLM gave none" in plan.grounding
    moved = task_from_nav(replace(g1_task, goal=replace(g1_task.goal, position=(0.0, 0.0))))
    assert ground_missing_goal(MotionPlan(), moved) == plan  # from I_0 and the words, not the task's goal


def test_a_pixels_only_judge_reads_no_sim_fact(g1_task):
    task = task_from_nav(g1_task)
    video = SimRehearsalGenerator().generate(task, _first_prompt(task, "sim"), seed=0)
    bare = Video(video.frames, video.fps, video.generator)
    judge = MetricEvaluator()  # the default judge: pixels only
    with_facts, without = judge.evaluate(task, video, Prompt("")), judge.evaluate(task, bare, Prompt(""))
    # The same verdict (OpenCV's threaded optical flow may differ in the last digits, and a graded miss with it).
    assert with_facts.scores.as_dict() == pytest.approx(without.scores.as_dict(), abs=1e-2)
    assert with_facts.critique.failure_modes == without.critique.failure_modes
    # The same measurements.
    a, b = with_facts.critique.measurements, without.critique.measurements
    assert a.keys() == b.keys()
    for key in a:  # numbers (and lists of them) to the rounding they are reported with, the rest exactly
        numeric = isinstance(a[key], float) or (isinstance(a[key], list) and all(isinstance(v, float) for v in a[key]))
        same = a[key] == pytest.approx(b[key], rel=1e-2, abs=5e-3) if numeric else a[key] == b[key]
        assert same, (key, a[key], b[key])
    # Lying facts change nothing either; the oracle judge does read them.
    lying = replace(video, info={**video.info, "collided": True, "poses": [[0, 0, 1.2, 0]] * len(video.frames),
                                 "max_speed_fraction": 9.0})
    assert judge.evaluate(task, lying, Prompt("")).scores.as_dict() == pytest.approx(without.scores.as_dict(), abs=1e-2)
    assert OracleMetricEvaluator().evaluate(task, lying, Prompt("")).scores.as_dict() != pytest.approx(without.scores.as_dict(), abs=1e-2)


def test_the_pixels_only_judge_sees_a_clip_stop_short_of_its_landmark():
    """With no camera path from the generator, arrival is judged on a path estimated from the clip's flow
    and the prompt: a clip that covers half its planned way to the red marker stops short of it."""
    task = task_from_nav(make_task_suite("g1", "val", "straight_line")[1])
    assert "red marker" in task.instruction
    prompt = _first_prompt(task, "sim")
    m = prompt.motion
    half = replace(prompt, motion=m.with_(goal_forward_m=m.goal_forward_m / 2, goal_left_m=m.goal_left_m / 2,
                                          distance_m=m.distance_m / 2))
    judge = MetricEvaluator()
    verdicts = {}
    for name, p in (("full", prompt), ("half", half)):
        video = SimRehearsalGenerator().generate(task, p, seed=0)
        verdicts[name] = judge.evaluate(task, Video(video.frames, video.fps, video.generator), p).critique
    assert "scale_mismatch_short" not in verdicts["full"].failure_modes
    assert "scale_mismatch_short" in verdicts["half"].failure_modes
    assert verdicts["half"].measurements["arrival_miss_m"] > 0.6


def test_pixel_path_turns_with_the_flow_and_travels_what_the_floor_measured():
    from stage1_agent.evaluators.arrival import pixel_path

    yaw = np.r_[np.zeros(10), np.full(10, np.pi / 20)]  # straight, then 90 deg left
    unread = np.full(20, np.nan)
    path = pixel_path(yaw, np.ones(20), unread, length_m=4.0)  # no floor reading: the prompt's length
    assert path.shape == (21, 4) and np.allclose(path[0], 0.0)
    assert path[-1, 3] == pytest.approx(np.pi / 2)
    assert np.sum(np.hypot(*np.diff(path[:, :2], axis=0).T)) == pytest.approx(4.0)
    assert path[10, 0] == pytest.approx(2.0) and path[-1, 1] > 1.0  # forward first, then to the left
    floor = np.r_[np.full(14, 0.1), np.zeros(6)]  # the floor says: 1.4 m, then a stall
    stalled = pixel_path(yaw, np.ones(20), floor, length_m=4.0)
    assert np.sum(np.hypot(*np.diff(stalled[:, :2], axis=0).T)) == pytest.approx(1.4)  # never stretched to the plan
    gaps = floor.copy()
    gaps[3] = np.nan  # an unread pair while the view expands travels the median of the read ones (0.1 m)
    assert np.sum(np.hypot(*np.diff(pixel_path(yaw, np.ones(20), gaps, 4.0)[:, :2], axis=0).T)) == pytest.approx(1.4)
    assert np.allclose(pixel_path(np.zeros(5), np.zeros(5), np.full(5, np.nan), 3.0)[:, :2], 0.0)  # no travel


def _history(nav: NavTask) -> tuple[list, np.ndarray | None]:
    from stage1_agent.config import Stage1Config
    from stage1_agent.runner import build_loop

    result = build_loop(Stage1Config(k_max=3), LongTermMemory(None)).run(task_from_nav(nav))
    steps = [(r.prompt.text, r.generator, r.scores, r.critique.failure_modes, r.refinement, r.accepted)
             for r in result.iterations]
    return steps, None if result.best_video is None else result.best_video.frames


def test_the_default_loop_runs_only_honest_backends():
    from stage1_agent.config import Stage1Config
    from stage1_agent.runner import build_loop

    loop = build_loop(Stage1Config(), LongTermMemory(None))
    names = [*loop.generators, loop.vlm.name, loop.evaluator.name, loop.orchestrator.name]
    assert names == ["sim", "egomotion", "template", "metric", "rule"]
    assert not [type(c).__name__ for c in loop.components if "oracle" in type(c).__name__.lower()]


def test_the_whole_loop_is_blind_to_the_true_goal_and_to_unseen_boxes(g1_task):
    """Every iteration (prompt, scores, verdict, refinement) and the returned clip are the same when the
    true goal moves or a box appears where I_0 cannot see; a second run gives them again (a fixed seed)."""
    moved = replace(g1_task, goal=replace(g1_task.goal, position=(g1_task.goal.position[0] + 2.0,
                                                                   g1_task.goal.position[1] - 1.5)))
    changed = SceneWithBox(**{**g1_task.__dict__, "extra": _beside(g1_task)})
    base_steps, base_clip = _history(g1_task)
    assert base_steps and base_clip is not None
    for nav in (g1_task, moved, changed):
        steps, clip = _history(nav)
        assert steps == base_steps
        np.testing.assert_array_equal(clip, base_clip)
