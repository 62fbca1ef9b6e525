"""Reference gaps: a reference video that differs from the world in looks, speed, start and camera."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from actionnav.envs.configuration import ActionNavEnvConfig
from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.expert import run_expert
from actionnav.envs.gym_env import METRICS_FILE, ActionNavEnv
from actionnav.envs.looks import Look, apply_look, grade_frames
from actionnav.envs.mjcf import scene_model
from actionnav.envs.planning import box_distance
from actionnav.envs.reference_gap import GAPS, ReferenceGap, draw_gap, reference_start, render_reference
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import make_task_suite
from actionnav.schema import ENV_EXPERT_ACTION, ENV_LIVE_CAMERA, ENV_REFERENCE_LENGTH, ENV_REFERENCE_VIDEO

SIZE = 64


@pytest.fixture(scope="module")
def task():
    return make_task_suite("g1", "val", category="straight_line")[0]


def test_draws_are_per_task_repeatable_and_name_their_parts(task):
    other = make_task_suite("g1", "val", category="straight_line")[1]
    assert draw_gap("all", task, 3) == draw_gap("all", task, 3)
    draws = {draw_gap("all", t, s) for t in (task, other) for s in range(4)}
    assert len(draws) > 4  # tasks and seeds give other variants
    assert draw_gap("none", task).is_identity
    speed, offset, camera = draw_gap("speed", task), draw_gap("offset", task), draw_gap("camera", task)
    assert speed.speed in (0.7, 1.4) and speed.look is None and speed.offset_m == 0
    assert offset.offset_m == pytest.approx(0.3) and abs(offset.offset_yaw_deg) == pytest.approx(10)
    assert abs(camera.camera_dz_m) == pytest.approx(0.1) and abs(camera.camera_dfov_deg) == pytest.approx(10)
    assert camera.speed == 1.0 and camera.look is None
    a = draw_gap("all", task)
    assert a.look is not None and a.look.set == "eval" and a.speed != 1.0 and a.offset_m and a.camera_dz_m
    with pytest.raises(ValueError, match="choose one of"):
        draw_gap("fog", task)


def test_look_sets_are_disjoint_in_hue_and_change_only_appearance(task):
    for i in range(8):
        hues = [Look(i, s).hue_deg(Look(i, s).rng()) for s in ("train", "eval")]
        assert [int(h // 30) % 2 for h in hues] == [0, 1]
    emb = get_embodiment("g1")
    plain, looked = scene_model(task.scene(), emb), scene_model(task.scene(), emb)
    apply_look(looked, Look(0, "eval"))
    assert not np.array_equal(plain.tex_data, looked.tex_data)
    assert not np.allclose(plain.mat_rgba, looked.mat_rgba)
    assert not np.allclose(plain.light_diffuse, looked.light_diffuse)
    np.testing.assert_array_equal(plain.geom_size, looked.geom_size)
    np.testing.assert_array_equal(plain.geom_pos, looked.geom_pos)
    train = scene_model(task.scene(), emb)
    apply_look(train, Look(0, "train"))
    assert not np.array_equal(train.tex_data, looked.tex_data)
    # The physics is the world's: the expert drives the same commands in a room of another look.
    a = run_expert(task, sim=NavSim(task.scene(), emb, task.start_pose, SIZE))
    b = run_expert(task, sim=NavSim(task.scene(), emb, task.start_pose, SIZE, look=Look(0, "eval")))
    np.testing.assert_array_equal(a.commands, b.commands)


def test_grade_keeps_shape_and_dtype():
    frames = np.random.default_rng(0).integers(0, 256, (3, 16, 16, 3), dtype=np.uint8)
    out = grade_frames(frames, Look(2))
    assert out.shape == frames.shape and out.dtype == np.uint8 and not np.array_equal(out, frames)


def test_offset_start_is_free_and_turned(task):
    gap = draw_gap("offset", task, 1)
    x, y, z, yaw = reference_start(task, gap)
    assert math.hypot(x - task.start_pose[0], y - task.start_pose[1]) == pytest.approx(0.3, abs=1e-6)
    assert math.degrees(yaw - task.start_pose[3]) == pytest.approx(gap.offset_yaw_deg)
    assert z == task.start_pose[2]
    assert float(box_distance(task.scene(), np.array([x, y]))) > get_embodiment("g1").radius


def test_speed_and_camera_gaps_change_the_reference_as_named(task):
    base = render_reference(task, draw_gap("none", task), SIZE)
    fast = render_reference(task, ReferenceGap(name="speed", speed=1.4), SIZE)
    slow = render_reference(task, ReferenceGap(name="speed", speed=0.7), SIZE)
    assert base.success and fast.success and slow.success
    assert len(fast.commands) < len(base.commands) < len(slow.commands)
    camera = draw_gap("camera", task)
    high = render_reference(task, camera, SIZE)
    np.testing.assert_allclose(high.poses[0, 2] - base.poses[0, 2], camera.camera_dz_m, atol=1e-6)
    assert np.abs(high.frames[0].astype(int) - base.frames[0]).mean() > 5


def test_env_serves_the_gapped_reference_and_records_the_gap(task, tmp_path):
    plain = ActionNavEnv(task, "straight_line", image_size=SIZE, expose_expert_action=True)
    gapped = ActionNavEnv(task, "straight_line", image_size=SIZE, expose_expert_action=True, metrics_dir=str(tmp_path),
                          reference_gap="all", reference_gap_seed=5)
    obs_p, _ = plain.reset(seed=0)
    obs_g, _ = gapped.reset(seed=0)
    n_p, n_g = int(obs_p[ENV_REFERENCE_LENGTH][0]), int(obs_g[ENV_REFERENCE_LENGTH][0])
    np.testing.assert_array_equal(obs_p["pixels"][ENV_LIVE_CAMERA], obs_g["pixels"][ENV_LIVE_CAMERA])  # the world is the same
    np.testing.assert_array_equal(obs_p[ENV_REFERENCE_VIDEO][0], obs_p["pixels"][ENV_LIVE_CAMERA])
    assert np.abs(obs_g[ENV_REFERENCE_VIDEO][0].astype(int) - obs_g["pixels"][ENV_LIVE_CAMERA]).mean() > 10
    gap = draw_gap("all", task, 5)
    assert n_g - 1 == len(render_reference(task, gap, SIZE).commands) != n_p - 1
    # The blind-replay bound replays what drove the reference, not the expert's own route.
    done, steps = False, 0
    while not done:
        obs_g, _, term, trunc, info = gapped.step(obs_g[ENV_EXPERT_ACTION])
        done, steps = term or trunc, steps + 1
    record = json.loads((tmp_path / METRICS_FILE).read_text().splitlines()[-1])
    assert record["reference_gap"] == "all" and record["gap_speed"] == gap.speed
    assert record["gap_offset_m"] == pytest.approx(0.3) and record["gap_look"] == gap.look.index
    assert record["gap_duration_ratio"] == pytest.approx((n_g - 1) / len(gapped.expert.commands))
    plain.close()
    gapped.close()


def test_config_rejects_unknown_gaps_and_a_gap_on_a_given_video(task):
    assert ActionNavEnvConfig(reference_gap="camera").gym_kwargs["reference_gap"] == "camera"
    with pytest.raises(ValueError, match="choose one of"):
        ActionNavEnvConfig(reference_gap="blur")
    with pytest.raises(ValueError, match="drop one of the two"):
        ActionNavEnvConfig(reference_gap="all", reference_dataset="/data/refs")
    with pytest.raises(ValueError, match="use reference_gap=none"):
        ActionNavEnv(task, "straight_line", reference_video=np.zeros((2, 8, 8, 3), np.uint8), reference_gap="speed")
    assert set(GAPS) == {"none", "appearance", "speed", "offset", "camera", "all"}


def test_training_gaps_use_the_train_looks_and_leave_the_live_episode_alone(task):
    from actionnav.datasets.build_sim import BuildConfig, plan_episodes
    from actionnav.datasets.sim_episodes import EpisodePlan, simulate_episode

    plans = plan_episodes(BuildConfig(out=None, recipe="g1_sim", episodes=40, gap_fraction=0.5))
    assert plans == plan_episodes(BuildConfig(out=None, recipe="g1_sim", episodes=40, gap_fraction=0.5))
    train = [p for p in plans if p.split == "train"]
    gapped = [p for p in train if not p.gap.is_identity]
    assert 0.25 * len(train) < len(gapped) < 0.75 * len(train)
    assert all(p.gap.name.startswith("train:") and p.gap.speed == 1.0 for p in gapped)
    assert all(p.gap.look.set == "train" for p in gapped if p.gap.look is not None)
    assert all(p.gap.is_identity for p in plans if p.split == "val")
    assert all(p.gap.is_identity for p in plan_episodes(BuildConfig(out=None, recipe="g1_sim", episodes=40)))
    gap = next(p.gap for p in gapped if p.gap.look is not None)
    plain = simulate_episode(EpisodePlan(0, task, "train", False, 0))
    other = simulate_episode(EpisodePlan(0, task, "train", False, 0, gap))
    np.testing.assert_array_equal(plain.live, other.live)
    np.testing.assert_array_equal(plain.action, other.action)
    assert np.abs(other.reference[0].astype(int) - other.live[0]).mean() > 10
    with pytest.raises(ValueError, match="gap-fraction"):
        BuildConfig(out=None, gap_fraction=1.5)


def test_reference_window_cameras_follow_the_clock_or_the_live_view(task):
    from actionnav.schema import ENV_REFERENCE_CAMERA, reference_window_camera

    clock = ActionNavEnv(task, "straight_line", image_size=SIZE, reference_window=(2, 4))
    tracked = ActionNavEnv(task, "straight_line", image_size=SIZE, reference_window=(2, 4),
                           reference_alignment="thumbnail")
    obs_c, _ = clock.reset(seed=0)
    obs_t, _ = tracked.reset(seed=0)
    video = obs_c[ENV_REFERENCE_VIDEO]
    n = int(obs_c[ENV_REFERENCE_LENGTH][0])
    for step in range(1, 9):  # the robot stands still: the clock runs on, the tracker does not
        obs_c, *_ = clock.step(np.zeros(3))
        obs_t, *_ = tracked.step(np.zeros(3))
        np.testing.assert_array_equal(obs_c["pixels"][ENV_REFERENCE_CAMERA], video[min(step, n - 1)])
        np.testing.assert_array_equal(obs_c["pixels"][reference_window_camera(4)], video[min(step + 4, n - 1)])
    index = next(i for i in range(n) if np.array_equal(video[i], obs_t["pixels"][ENV_REFERENCE_CAMERA]))
    assert index <= 2
    np.testing.assert_array_equal(obs_t["pixels"][reference_window_camera(2)], video[index + 2])
    assert set(obs_t["pixels"]) == {"front", ENV_REFERENCE_CAMERA, "reference_plus2", "reference_plus4"}
    assert tracked.observation_space["pixels"]["reference_plus4"].shape == (SIZE, SIZE, 3)
    cfg = ActionNavEnvConfig(reference_window=[2, 4], reference_alignment="thumbnail")
    assert cfg.features_map["pixels/reference_plus4"] == "observation.images.reference_plus4"
    assert "pixels/reference_plus2" in cfg.features and cfg.gym_kwargs["reference_window"] == (2, 4)
    with pytest.raises(ValueError, match="choose one of"):
        ActionNavEnvConfig(reference_alignment="pose")
    with pytest.raises(ValueError, match="positive frame offsets"):
        ActionNavEnv(task, "straight_line", reference_window=(0, 2))
    clock.close()
    tracked.close()
