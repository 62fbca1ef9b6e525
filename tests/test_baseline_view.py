"""The baselines' view: FlowDiT's reference window as cameras, a zero state, the source's actions."""

from __future__ import annotations

import json

import pytest
import torch
from lerobot.datasets import LeRobotDataset

from actionnav import schema
from actionnav.datasets.baseline_view import build_baseline_view


def test_window_cameras_hold_the_reference_ahead_and_the_state_is_zero(toy_dataset, tmp_path):
    repo_id, root = toy_dataset
    dst = build_baseline_view(root, tmp_path / "view", (2, 4))
    src = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    view = LeRobotDataset("local/view", root=dst, video_backend="pyav")
    assert view.num_episodes == src.num_episodes and view.num_frames == src.num_frames
    assert {schema.reference_window_image(2), schema.reference_window_image(4)} <= set(view.meta.video_keys)
    lo, hi = int(src.meta.episodes[0]["dataset_from_index"]), int(src.meta.episodes[0]["dataset_to_index"])

    def close(a, b):  # two AV1 encodes apart
        return float((a - b).abs().mean()) < 0.03

    for t in (0, 5, hi - lo - 3, hi - lo - 1):
        item = view[lo + t]
        ahead = src[lo + min(t + 4, hi - lo - 1)][schema.REFERENCE_IMAGE]
        assert close(item[schema.reference_window_image(4)], ahead)
        assert close(item[schema.REFERENCE_IMAGE], src[lo + t][schema.REFERENCE_IMAGE])
        assert torch.equal(item[schema.ACTION], src[lo + t][schema.ACTION])
        assert not item[schema.STATE].any()
    assert not close(view[lo][schema.reference_window_image(4)], src[lo][schema.REFERENCE_IMAGE])  # it is ahead
    assert not any(p.name.endswith(".partial") for p in tmp_path.iterdir())
    with pytest.raises(ValueError, match="positive frame offsets"):
        build_baseline_view(root, tmp_path / "bad", (0,))
    with pytest.raises(FileNotFoundError, match="not a LeRobotDataset"):
        build_baseline_view(tmp_path / "nothing", tmp_path / "bad", (2,))
    if (root / schema.SIDECAR_FILE).exists():
        assert json.loads((dst / schema.SIDECAR_FILE).read_text())["baseline_view"]["reference_window"] == [2, 4]
