"""Property-based fuzzing of what users and sensors feed in: the policy's processing, the env's step, the parser.

Invariants: every command is finite and inside the limits; non-finite input ends as a stop; user text never
raises. CI runs the bounded `ci` profile (100 cases per test, 1000 for the parser; tests/conftest.py);
`HYPOTHESIS_PROFILE=deep` runs 20 times as many.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from actionnav import schema

pytestmark = pytest.mark.fuzz

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32)
PIXEL = st.one_of(st.floats(0, 255, width=32), st.sampled_from([np.nan, np.inf, -np.inf]))
WORDS = st.sampled_from(["9" * 400, "1e9", "walk", "forward", "turn", "left", "right", "do not", "don't", "stay", "stop", "never", "to the",
                         "door", "around", "back", "up", "degrees", "90", "meters", "3", ",", ".", "keep going", "and",
                         "not", "without", "hitting", "in place", "slightly", "Geh", "zur", "Tür", "", " ", "\t"])
INSTRUCTIONS = st.one_of(st.text(max_size=80), st.lists(WORDS, max_size=12).map(" ".join))


@pytest.fixture(scope="module")
def flowdit(tiny_backbones):
    """A random tiny FlowDiT with an asymmetric action range (where "0 normalised" is forward motion)."""
    from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
    from lerobot_flowdit.processor_flowdit import make_flowdit_pre_post_processors
    from tests.helpers import tiny_config

    cfg = tiny_config(tiny_backbones, closed_loop=True, image_size=32, flow_image_size=16)
    torch.manual_seed(0)
    policy = FlowDiTPolicy(cfg).eval()
    stats = {schema.ACTION: {"min": torch.tensor([0.0, -0.2, -1.0]), "max": torch.tensor([0.8, 0.2, 1.0])}}
    pre, post = make_flowdit_pre_post_processors(cfg, dataset_stats=stats)
    return policy, pre, post


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow], deadline=None)
@given(data=st.data(), instruction=INSTRUCTIONS, uint8=st.booleans(), length=st.integers(1, 5),
       poison=st.sampled_from(["none", "some", "reference", "live"]))
def test_policy_commands_are_finite_bounded_and_stop_on_non_finite_input(flowdit, data, instruction, uint8, length,
                                                                        poison):
    policy, pre, post = flowdit
    shape = (length, 12, 12, 3)
    if uint8:
        video = data.draw(hnp.arrays(np.uint8, shape, elements=st.integers(0, 255)))
    else:
        video = data.draw(hnp.arrays(np.float32, shape, elements=st.floats(0, 255, width=32)))
    video = video.astype(np.float32)
    live = data.draw(hnp.arrays(np.float32, (3, 12, 12), elements=st.floats(0, 1, width=32)))
    if poison == "some":
        video.reshape(-1)[data.draw(st.integers(0, video.size - 1))] = data.draw(st.sampled_from([np.nan, np.inf]))
    elif poison == "reference":
        video[:] = np.nan
    elif poison == "live":
        live[:] = np.inf
    batch = {
        schema.REFERENCE_VIDEO: torch.from_numpy(video)[None],
        schema.REFERENCE_LENGTH: torch.tensor([[float(length)]]),
        schema.LIVE_IMAGE: torch.from_numpy(live)[None],
        schema.STATE: torch.zeros(1, len(schema.STATE_NAMES)),
        "task": [instruction],
    }
    policy.reset()
    for _ in range(2):
        command = post(policy.select_action(pre(batch)))
        assert command.shape == (1, 3) and torch.isfinite(command).all()
        assert (command.abs() <= 1.0).all()
        if poison in ("reference", "live"):
            assert torch.equal(command, torch.zeros(1, 3))  # a stop in physical units, not "0 normalised"


@pytest.fixture(scope="module")
def env():
    from actionnav.envs.gym_env import ActionNavEnv
    from actionnav.envs.tasks import make_task_suite

    task = make_task_suite("wheeled", "val")[0]
    env = ActionNavEnv(task, suite="wheeled/all", episode_length=40, image_size=16)
    yield env
    env.close()


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture], deadline=None)
@given(actions=st.lists(hnp.arrays(np.float64, (3,), elements=ANY_FLOAT), min_size=1, max_size=12))
def test_env_step_takes_any_command_and_applies_only_bounded_finite_ones(env, actions):
    env.reset(seed=0)
    stops = 0
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        applied = env._commands[-1]
        assert np.isfinite(applied).all() and (np.abs(applied) <= 1.0).all()
        if not np.isfinite(a).all():
            stops += 1
            assert np.array_equal(applied[~np.isfinite(a)], np.zeros(int((~np.isfinite(a)).sum())))
        assert np.isfinite(obs["agent_pos"]).all() and np.isfinite(reward)
        assert obs["pixels"]["front"].dtype == np.uint8
        if terminated or truncated:
            break
    assert env._nonfinite_stops >= stops


@settings(deadline=None, max_examples=10 * settings.default.max_examples)
@given(text=INSTRUCTIONS, embodiment=st.sampled_from(["g1", "wheeled", "drone"]))
def test_parser_reads_any_text_without_raising_and_never_invents_a_route(text, embodiment):
    from stage1_agent.intent import parse_instruction
    from stage1_agent.vlms.motion_text import describe, plan_from_intent

    intent = parse_instruction(text)
    assert intent.forward in (-1, 0, 1) and intent.lateral in (-1, 0, 1) and intent.turn_sign in (-1, 0, 1)
    assert 0.0 <= intent.turn_deg <= 720.0 and intent.kind in ("straight", "obstacle", "path", "turning", "stay", "unknown")
    if not intent.understood or intent.stay:
        assert not intent.moves and intent.forward == 0 and intent.turn_sign == 0
    plan = plan_from_intent(intent, embodiment)
    assert intent.distance_m is None or 0.0 <= intent.distance_m <= 50.0
    assert np.isfinite([plan.forward, plan.lateral, plan.turn_deg, plan.distance_m]).all()
    assert describe(plan, embodiment)
