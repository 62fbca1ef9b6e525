"""A stalled route goes round what stopped it: the judge reads the stall point from the clip's camera path,
the `route_around` refinement adds it to the plan, and the planner takes it for an obstacle."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.expert import ExpertParams, plan_task_route
from actionnav.envs.tasks import make_task_suite
from stage1_agent.evaluators.arrival import BLOCK_AHEAD_M, plan_shortfall, stall_block
from stage1_agent.generators.sim import BLOCK_RADIUS_M, SimRehearsalGenerator, _world
from stage1_agent.intent import parse_instruction
from stage1_agent.records import MotionPlan, Prompt, Video
from stage1_agent.refinements import apply_refinement

RADIUS = get_embodiment("g1").radius
INSTRUCTION = "Walk past the pallet and stop on the other side."


def _prompt(fwd: float = 4.0, left: float = 0.0) -> Prompt:
    return Prompt("walk ahead", motion=MotionPlan(goal_forward_m=fwd, goal_left_m=left, distance_m=math.hypot(fwd, left)))


def _clip(path_xy: np.ndarray, yaw0: float = 0.7, origin=(3.0, -1.0)) -> Video:
    """A clip whose camera path (start frame `path_xy`) is given as world poses from a start at `origin`, `yaw0`."""
    c, s = math.cos(yaw0), math.sin(yaw0)
    world = [[origin[0] + c * x - s * y, origin[1] + s * x + c * y, 1.2, yaw0] for x, y in path_xy]
    return Video(np.zeros((len(world), 8, 8, 3), np.uint8), 10, "sim", info={"poses": world})


def test_the_judge_places_the_block_just_ahead_of_where_a_stalled_clip_ends():
    intent, prompt = parse_instruction(INSTRUCTION), _prompt()
    stalled = _clip(np.stack([np.linspace(0.0, 1.5, 16), np.linspace(0.0, 0.5, 16)], axis=1))
    shortfall = plan_shortfall(stalled, prompt, intent)
    assert shortfall > 2.0
    point = np.array(stall_block(stalled, RADIUS, shortfall))
    way = np.array([1.5, 0.5]) / np.hypot(1.5, 0.5)  # along the last motion, past the body's edge
    np.testing.assert_allclose(point, np.array([1.5, 0.5]) + way * (RADIUS + BLOCK_AHEAD_M), atol=1e-3)
    # a clip that reaches its plan did not stall; one that never moved says nothing about where it was blocked
    arrived = _clip(np.stack([np.linspace(0.0, 3.9, 16), np.zeros(16)], axis=1))
    assert stall_block(arrived, RADIUS, plan_shortfall(arrived, prompt, intent)) is None
    still = _clip(np.zeros((16, 2)))
    assert stall_block(still, RADIUS, plan_shortfall(still, prompt, intent)) is None


def test_route_around_adds_the_measured_block_and_stacks_them():
    intent = parse_instruction(INSTRUCTION)
    once = apply_refinement(_prompt(), "route_around", intent, {"blocked_at": [1.2, 0.3]})
    twice = apply_refinement(once, "route_around", intent, {"blocked_at": [2.0, -0.4]})
    assert once.motion.blocked_m == ((1.2, 0.3),) and twice.motion.blocked_m == ((1.2, 0.3), (2.0, -0.4))
    assert twice.edits == ("route_around", "route_around") and twice.motion.goal_forward_m == 4.0
    assert apply_refinement(_prompt(), "route_around", intent, {}).motion.blocked_m == ()
    # reports store plans as JSON: the blocked points come back as the same tuples
    assert MotionPlan.from_dict(twice.motion.to_dict()) == twice.motion


def test_the_planner_keeps_clear_of_a_blocked_point():
    nav = make_task_suite("g1", "train", category="straight_line")[0]
    gen, emb = SimRehearsalGenerator(), get_embodiment("g1")
    ahead = (1.0, 0.0)  # start frame: on the straight way out, in the free floor the first view shows
    goal = _world(nav, (2.5, 0.0))
    task = replace(nav, goal=replace(nav.goal, position=goal))

    def closest(route: np.ndarray) -> float:
        return float(np.min(np.linalg.norm(route - np.array(_world(nav, ahead))[None], axis=1)))

    free, _ = plan_task_route(task, emb, ExpertParams(), gen.known_map(nav))
    blocked, _ = plan_task_route(task, emb, ExpertParams(), gen.known_map(nav, blocked=(ahead,)))
    assert closest(free) < 0.2  # without the block the route runs straight through the point ...
    assert closest(blocked) > BLOCK_RADIUS_M + RADIUS  # ... with it, round it by at least the body's radius


def test_a_face_a_clip_showed_joins_the_map_and_the_goal_keeps_clear_of_it():
    from stage1_agent.generators.sim import _reachable

    nav = make_task_suite("g1", "train", category="straight_line")[0]
    gen, emb = SimRehearsalGenerator(), get_embodiment("g1")
    face = tuple((2.0, round(left, 2)) for left in np.arange(-0.6, 0.61, 0.1))  # a wall across the way, 2 m ahead
    inflate = emb.radius + 0.12
    plain, shown = gen.known_map(nav)(inflate), gen.known_map(nav, seen=face)(inflate)
    on_face = np.array(_world(nav, (2.0, 0.0)))
    assert plain.clearance_at(on_face) > inflate and shown.clearance_at(on_face) < 0.1
    # a goal planned just short of the face moves clear of it, and the route ends there, not in the wall
    goal = np.array(_reachable(nav, nav.start_pose[:2], _world(nav, (1.8, 0.0)), gen.known_map(nav, seen=face)))
    assert shown.clearance_at(goal) >= inflate
    ahead = (goal - np.asarray(nav.start_pose[:2])) @ np.array([math.cos(nav.start_pose[3]), math.sin(nav.start_pose[3])])
    assert ahead < 2.0 - inflate + 0.1 or abs(ahead - 2.0) > inflate  # in front of the face, or round its end
    # the plan carries the face through a report's JSON
    plan = MotionPlan(goal_forward_m=1.8, goal_left_m=0.0, seen_m=face)
    assert MotionPlan.from_dict(plan.to_dict()) == plan
