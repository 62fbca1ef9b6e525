"""The LeRobot EnvConfig: registration, features, create_envs (sync batch 1, async batch 2), metrics."""

import json

import numpy as np
import pytest
from lerobot.configs import FeatureType
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env_config
from lerobot.envs.utils import NEW_ROLLOUT_OPTION, env_to_policy_features, preprocess_observation

from actionnav import schema
from actionnav.envs.configuration import ActionNavEnvConfig
from actionnav.envs.report import load_records, write_report
from actionnav.envs.scripted import evaluate


def test_registered_with_features():
    cfg = make_env_config("actionnav", embodiment="wheeled")
    assert isinstance(cfg, ActionNavEnvConfig) and "actionnav" in EnvConfig.get_known_choices()
    assert cfg.features[schema.ACTION].type is FeatureType.ACTION and cfg.features[schema.ACTION].shape == (3,)
    pf = env_to_policy_features(cfg)
    assert pf[schema.LIVE_IMAGE].shape == (3, 224, 224) and pf[schema.STATE].shape == (4,)
    assert pf[schema.REFERENCE_IMAGE].shape == (3, 224, 224)  # the clock-aligned reference frame
    assert cfg.gym_kwargs["episode_length"] == cfg.episode_length
    with pytest.raises(ValueError, match="banking"):
        ActionNavEnvConfig(embodiment="g1", suite="banking")


def _check_obs(obs, n, t_ref, step=0):
    assert obs["pixels"]["front"].shape == (n, 224, 224, 3) and obs["pixels"]["front"].dtype == np.uint8
    assert obs["agent_pos"].shape == (n, 4)
    assert obs[schema.ENV_REFERENCE_VIDEO].shape == (n, t_ref, 224, 224, 3)
    p = preprocess_observation(obs)
    assert p[schema.LIVE_IMAGE].shape == (n, 3, 224, 224)
    assert p[schema.REFERENCE_VIDEO].shape == (n, t_ref, 224, 224, 3) and float(p[schema.REFERENCE_VIDEO].max()) > 1.0
    assert p[schema.REFERENCE_LENGTH].shape == (n, 1) and p[schema.STATE].shape == (n, 4)
    length = int(p[schema.REFERENCE_LENGTH][0, 0])
    video = obs[schema.ENV_REFERENCE_VIDEO][0]
    np.testing.assert_array_equal(video[length - 1], video[-1])  # padded with its last frame
    np.testing.assert_array_equal(obs["pixels"][schema.ENV_REFERENCE_CAMERA][0], video[min(step, length - 1)])
    assert p[schema.REFERENCE_IMAGE].shape == (n, 3, 224, 224)


@pytest.mark.parametrize("n_envs,use_async", [(1, False), (2, True)])
def test_short_rollout_through_create_envs(tmp_path, n_envs, use_async):
    cfg = ActionNavEnvConfig(embodiment="g1", suite="turning", task_ids=[0], metrics_dir=str(tmp_path),
                             episode_length=60, reference_frames=64)
    envs = cfg.create_envs(n_envs, use_async)
    assert list(envs) == ["turning"] and list(envs["turning"]) == [0]
    env = envs["turning"][0]
    try:
        obs, info = env.reset(seed=list(range(n_envs)), options={NEW_ROLLOUT_OPTION: True})
        _check_obs(obs, n_envs, 64)
        assert list(env.call("task_description"))[0].endswith(".")
        assert env.call("_max_episode_steps")[0] <= 60
        for step in range(1, 6):
            obs, reward, term, trunc, info = env.step(np.array([[np.nan, 5.0, -0.3]] * n_envs, dtype=np.float32))
            assert "is_success" in info
            _check_obs(obs, n_envs, 64, step)
        assert env.call("render")[0].shape == (224, 224, 3)
    finally:
        env.close()


def test_sync_vector_env_hands_out_the_reference_once(tmp_path):
    """The batched reference is the sub-env's uint8 video as float32: one array for the whole episode."""
    import torch

    cfg = ActionNavEnvConfig(embodiment="g1", suite="turning", task_ids=[0, 1], metrics_dir=str(tmp_path),
                             episode_length=8, reference_frames=16)
    envs = cfg.create_envs(1)["turning"]
    # one space for all of them: a Box holds full-size bound arrays, 240 MB per copy at T_ref = 200
    assert envs[0].single_observation_space is envs[1].single_observation_space
    env = envs[0]
    try:
        obs, _ = env.reset(seed=[0], options={NEW_ROLLOUT_OPTION: True})
        ref = obs[schema.ENV_REFERENCE_VIDEO]
        assert ref.dtype == np.float32 and env.observation_space[schema.ENV_REFERENCE_VIDEO].contains(ref)
        assert env.single_observation_space[schema.ENV_REFERENCE_VIDEO].dtype == np.float32
        np.testing.assert_array_equal(ref[0], env.call("padded_reference")[0])
        assert float(ref.max()) > 1.0  # 0..255, as lerobot-eval's float() of the uint8 video gave
        assert schema.ENV_REFERENCE_VIDEO not in env._ensure().observation_space  # the sub-envs step without it
        for _ in range(3):
            obs, *_ = env.step(np.zeros((1, 3), np.float32))
            assert obs[schema.ENV_REFERENCE_VIDEO] is ref
        converted = preprocess_observation(obs)[schema.REFERENCE_VIDEO]
        assert converted.data_ptr() == torch.from_numpy(ref).data_ptr()  # no copy, no conversion per step
    finally:
        env.close()


def test_expert_replay_and_random_through_vector_envs(tmp_path):
    cfg = ActionNavEnvConfig(embodiment="wheeled", suite="all", task_ids=[0], metrics_dir=str(tmp_path))
    expert = evaluate(cfg, "expert")
    assert expert["per_suite"]["wheeled/all"]["SR"] == 100.0
    assert expert["per_suite"]["wheeled/all"]["ATE_m"] < 0.05 and expert["per_suite"]["wheeled/all"]["DA"] > 95
    rand = evaluate(cfg, "random")
    assert rand["per_suite"]["wheeled/all"]["SR"] <= 25.0
    records = load_records(tmp_path)
    assert len(records) == 8 and {"ate", "da", "spl", "ndtw", "suite", "embodiment"} <= set(records[0])
    report = write_report(tmp_path)
    assert json.loads((tmp_path / "actionnav_metrics.json").read_text()) == report


@pytest.mark.slow
@pytest.mark.parametrize("emb", ["g1", "wheeled", "drone"])
def test_expert_replay_sr_and_random_sr_full_suites(emb):
    cfg = ActionNavEnvConfig(embodiment=emb, split="val", episode_length=200)
    assert evaluate(cfg, "expert")["per_suite"][f"{emb}/all"]["SR"] >= 98.0
    assert evaluate(cfg, "random")["per_suite"][f"{emb}/all"]["SR"] <= 10.0


def test_one_record_per_episode_and_a_rerun_replaces_it(tmp_path, monkeypatch):
    """Stepping a finished env again writes nothing more; the report keeps each task's latest run only."""
    import actionnav.envs.gym_env as gym_env
    from actionnav.envs.tasks import make_task_suite

    task = make_task_suite("wheeled", "val")[0]
    env = gym_env.ActionNavEnv(task, suite="wheeled/all", episode_length=3, image_size=32, metrics_dir=str(tmp_path))
    try:
        for run_id in ("20260101T000000-1", "20260101T000500-2"):
            monkeypatch.setattr(gym_env, "RUN_ID", run_id)
            env.reset(seed=0)
            done = False
            while not done:
                _, _, terminated, truncated, _ = env.step(np.zeros(3))
                done = terminated or truncated
            for _ in range(2):  # a vector env keeps stepping the envs that are done
                env.step(np.zeros(3))
    finally:
        env.close()
    lines = (tmp_path / gym_env.METRICS_FILE).read_text().splitlines()
    assert [json.loads(line)["run_id"] for line in lines] == ["20260101T000000-1", "20260101T000500-2"]
    records = load_records(tmp_path)
    assert [r["run_id"] for r in records] == ["20260101T000500-2"]
    assert write_report(tmp_path)["n_records"] == 1


def test_non_finite_commands_are_stops_and_counted(tmp_path):
    """Raw NaN/inf and the policy's stop mark (-0.0 on every axis) stop the robot and are counted per episode."""
    import torch

    import actionnav.envs.gym_env as gym_env
    from actionnav.envs.metrics import aggregate
    from actionnav.envs.tasks import make_task_suite
    from lerobot_flowdit.processor_flowdit import VelocityLimitProcessorStep

    marked = VelocityLimitProcessorStep().action(torch.tensor([[float("nan"), 0.3, 0.1]]))[0].numpy()
    assert not marked.any()  # zero velocity in any consumer's eyes
    task = make_task_suite("g1", "val")[0]
    env = gym_env.ActionNavEnv(task, suite="g1/all", episode_length=6, image_size=32, metrics_dir=str(tmp_path))
    try:
        env.reset(seed=0)
        start = env._sim.pose.copy()
        commands = [marked, np.array([np.inf, 0.0, 0.0]), np.array([np.nan, np.nan, np.nan]), np.zeros(3),
                    np.array([0.0, -0.0, 0.0]), marked]
        for a in commands:
            _, _, terminated, truncated, info = env.step(a)
        assert truncated and info["nonfinite_stops"] == 4  # plain zeros are not counted
        assert np.hypot(*(env._sim.pose[:2] - start[:2])) < 0.05  # and nothing walked
    finally:
        env.close()
    records = [json.loads(line) for line in (tmp_path / gym_env.METRICS_FILE).read_text().splitlines()]
    assert aggregate(records)["g1/all"]["nonfinite_stops"] == 4


def test_a_nan_on_one_axis_stops_every_axis():
    from actionnav.envs.gym_env import ActionNavEnv
    from actionnav.envs.tasks import make_task_suite

    env = ActionNavEnv(make_task_suite("g1", "val")[0], suite="g1/all", episode_length=5, image_size=16)
    try:
        env.reset(seed=0)
        start = env._sim.pose.copy()
        for _ in range(5):
            *_, info = env.step(np.array([0.8, np.nan, 0.0]))  # full speed ahead with a broken lateral axis
        assert info["nonfinite_stops"] == 5
        assert np.hypot(*(env._sim.pose[:2] - start[:2])) < 0.01  # it stood (the axis-wise rule walked 0.12 m)
    finally:
        env.close()
