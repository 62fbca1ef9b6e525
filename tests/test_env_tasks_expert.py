"""Task suites have the required composition, held-out seeds, and the expert solves them."""

import math

import numpy as np
import pytest

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.episode import EpisodeMonitor
from actionnav.envs.expert import run_expert
from actionnav.envs.rehearsal import plan_route, render_route
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import SUITES, NavTask, make_task_suite, make_task_variants


@pytest.fixture(scope="module")
def suites():
    return {emb: make_task_suite(emb, "val") for emb in SUITES}


def test_suite_composition(suites):
    g1 = suites["g1"]
    assert len(g1) == 50
    counts = {c: sum(t.category == c for t in g1) for c in SUITES["g1"]}
    assert counts == {"straight_line": 15, "obstacle_avoidance": 16, "path_following": 10, "turning": 9}
    assert len(suites["drone"]) == 13 and len(suites["wheeled"]) == 12
    assert len({t.task_id for t in g1}) == 50
    assert len({t.instruction for t in g1}) > 25  # varied wording
    assert all(t.goal.yaw is not None for t in g1 if t.category == "turning")
    assert any(t.goal.altitude is not None and abs(t.goal.altitude - t.start_pose[2]) > 0.5 for t in suites["drone"])


def test_splits_use_disjoint_scene_seeds(suites):
    val = {t.scene_seed for t in suites["g1"]}
    train = {t.scene_seed for t in make_task_suite("g1", "train", category="turning")}
    variants = {t.scene_seed for t in make_task_variants("g1", 8)}
    assert not (val & train) and not (val & variants) and not (train & variants)
    fresh = make_task_suite("g1", "fresh")  # the final tables' range: the suite's layout, seeds nobody used
    assert [t.category for t in fresh] == [t.category for t in suites["g1"]] and {t.split for t in fresh} == {"fresh"}
    test = {t.scene_seed for t in make_task_suite("g1", "test")}
    assert not ({t.scene_seed for t in fresh} & (val | train | variants | test))


def test_task_round_trips_json(suites):
    t = suites["drone"][3]
    assert NavTask.from_dict(t.to_dict()) == t


def test_a_route_past_an_obstacle_says_where_it_ends(suites):
    """Ending past an obstacle, the words name a marker or say how far past its far face (to the half metre)."""
    from actionnav.envs.scenes import generate_scene
    from stage1_agent.targets import stated_past_m

    checked = 0
    for task in suites["g1"] + suites["wheeled"]:
        if task.category != "obstacle_avoidance" or "marker" in task.instruction:
            continue
        ob = next(b for b in generate_scene(task.scene_kind, task.scene_seed).solid_boxes if b.name == task.landmark)
        s, g = np.array(task.start_pose[:2]), np.array(task.goal.position)
        u = (g - s) / np.linalg.norm(g - s)
        past = float((g - np.array(ob.center[:2])) @ u) - (abs(ob.half[0] * u[0]) + abs(ob.half[1] * u[1]))
        said = stated_past_m(task.instruction)
        assert said is not None and said % 0.5 == 0 and abs(past - said) < 0.3, (task.instruction, past)
        checked += 1
    assert checked >= 5


@pytest.mark.parametrize("emb", sorted(SUITES))
def test_expert_solves_every_category(suites, emb):
    results = {}
    for task in suites[emb]:
        r = run_expert(task)
        results.setdefault(task.category, []).append(r.success and not r.collided)
        assert len(r.commands) <= task.max_steps
        assert np.all(np.abs(r.commands) <= 1.0)
    assert all(any(ok) for ok in results.values()), results  # every category is solvable
    assert np.mean([x for v in results.values() for x in v]) >= 0.98, results


def test_collision_is_detected_and_fails_the_task(suites):
    task = next(t for t in suites["g1"] if t.category == "straight_line")
    scene = task.scene()
    x0, x1, y0, y1 = scene.bounds
    # Face the nearest outer wall from 1 m away and walk into it.
    start = (x0 + 1.0, (y0 + y1) / 2 + 0.3, 1.2, math.pi)
    sim = NavSim(scene, get_embodiment("g1"), start)
    monitor = EpisodeMonitor(task.goal)
    monitor.start(sim.pose)
    for _ in range(30):
        info = sim.step(np.array([1.0, 0.0, 0.0]))
        monitor.update(sim.pose, info.body_velocity, info.collided, info.contact_geom)
    assert monitor.collided and not monitor.success
    assert monitor.contact_geom is not None
    assert sim.pose[0] > x0 + 0.2  # contacts stopped the robot: it did not pass through the wall


def test_rehearsal_api(suites):
    task = suites["g1"][0]
    commands = plan_route(task)
    assert commands.ndim == 2 and commands.shape[1] == 3
    r = render_route(task, commands)
    assert r.frames.shape == (len(commands) + 1, 224, 224, 3) and r.frames.dtype == np.uint8
    assert r.poses.shape == (len(commands) + 1, 4)
    assert r.success and r.reached_goal and not r.collided and r.min_clearance > 0
    slow = plan_route(task, speed_scale=0.5, clearance=0.25, stop_distance=0.2, seed=1)
    assert len(slow) > len(commands)
    assert not render_route(task, np.zeros((5, 3))).success  # not moving does not reach the goal
