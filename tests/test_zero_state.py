"""The zero-state view the state-reading baselines train on, and the env side of it."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from actionnav import schema
from actionnav.datasets.zero_state import build_zero_state_view
from actionnav.envs.configuration import ActionNavEnvConfig


def test_view_zeroes_the_state_and_keeps_everything_else(toy_dataset, tmp_path):
    from lerobot.datasets import LeRobotDataset

    repo_id, root = toy_dataset
    view = build_zero_state_view(root, tmp_path / "view")
    src, dst = LeRobotDataset(repo_id, root=root), LeRobotDataset(repo_id, root=view)
    assert dst.num_episodes == src.num_episodes and dst.num_frames == src.num_frames
    for i in (0, 7, src.num_frames - 1):
        a, b = src[i], dst[i]
        assert float(a[schema.STATE].abs().sum()) > 0 and float(b[schema.STATE].abs().sum()) == 0
        for key in (schema.ACTION, schema.LIVE_IMAGE, "episode_index", "task"):
            assert (a[key] == b[key]) if isinstance(a[key], str) else bool((a[key] == b[key]).all())
    stats = dst.meta.stats[schema.STATE]
    assert all(np.all(np.asarray(v) == 0) for k, v in stats.items() if k != "count")
    assert np.array_equal(stats["count"], src.meta.stats[schema.STATE]["count"])
    assert np.array_equal(dst.meta.stats[schema.ACTION]["mean"], src.meta.stats[schema.ACTION]["mean"])
    video = next((root / "videos").rglob("*.mp4"))  # videos are linked, not copied
    assert os.path.samefile(video, view / video.relative_to(root))
    assert json.loads((root / "meta" / "stats.json").read_text())[schema.STATE]["max"] != [0.0] * 4  # source untouched


def test_view_rebuilds_over_an_interrupted_one_and_refuses_bad_paths(toy_dataset, tmp_path):
    _, root = toy_dataset
    (tmp_path / ".view.partial" / "junk").mkdir(parents=True)
    build_zero_state_view(root, tmp_path / "view")
    assert not (tmp_path / ".view.partial").exists() and not (tmp_path / "view" / "junk").exists()
    with pytest.raises(FileNotFoundError, match="meta/info.json"):
        build_zero_state_view(tmp_path / "nothing", tmp_path / "v2")
    with pytest.raises(ValueError, match="outside"):
        build_zero_state_view(root, root / "inside")


def test_env_without_pose_reports_zero_state():
    seen = {}
    for expose in (True, False):
        cfg = ActionNavEnvConfig(embodiment="g1", suite="turning", task_ids=[0], episode_length=8,
                                 reference_frames=8, expose_pose=expose)
        env = cfg.create_envs(1)["turning"][0]
        try:
            obs, _ = env.reset(seed=[0])
            obs, *_ = env.step(np.array([[0.5, 0.0, 0.3]], dtype=np.float32))
            seen[expose] = obs["agent_pos"][0]
        finally:
            env.close()
    assert np.abs(seen[True]).sum() > 0 and not np.any(seen[False])
