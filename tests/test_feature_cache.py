"""Frozen-feature cache: same condition as the encoders, keyed invalidation, crash safety."""

from __future__ import annotations

import shutil

import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps

from lerobot_flowdit import feature_cache as fc
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.processor_flowdit import make_flowdit_pre_post_processors
from tests.helpers import tiny_config, write_toy_dataset


@pytest.fixture()
def dataset_copy(toy_dataset, tmp_path):
    repo_id, root = toy_dataset
    dst = tmp_path / "toy_nav"
    shutil.copytree(root, dst, ignore=shutil.ignore_patterns(fc.CACHE_DIR))
    return repo_id, dst


def test_cached_features_give_the_same_condition(dataset_copy, tiny_backbones):
    repo_id, root = dataset_copy
    cfg = tiny_config(tiny_backbones, use_feature_cache=True)
    meta = LeRobotDataset(repo_id, root=root).meta
    dataset = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    torch.manual_seed(0)
    cached = FlowDiTPolicy(cfg, dataset_meta=meta)
    assert cached.model.cache is not None
    plain = FlowDiTPolicy(tiny_config(tiny_backbones))
    plain.load_state_dict(cached.state_dict())
    pre, _ = make_flowdit_pre_post_processors(cfg, dataset_stats=meta.stats)
    loader = torch.utils.data.DataLoader(dataset, batch_size=6, shuffle=True, generator=torch.Generator().manual_seed(0))
    batch = pre(next(iter(loader)))
    assert "index" in batch and "task_index" in batch
    a = cached.eval().model.condition_from_window(batch)  # eval: no modality dropout, frozen statistics
    b = plain.eval().model.condition_from_window(batch)
    assert torch.allclose(a, b, atol=1e-4), (a - b).abs().max()


def test_key_changes_with_backbone_and_dataset(dataset_copy, tiny_backbones, tmp_path):
    repo_id, root = dataset_copy
    vision, text = (str(p) for p in tiny_backbones)
    key = fc.CacheKey.for_dataset(root, vision, text, 224)
    assert fc.CacheKey.for_dataset(root, vision, text, 224) == key
    assert fc.CacheKey.for_dataset(root, vision, text, 196).digest() != key.digest()
    assert fc.CacheKey.for_dataset(root, "facebook/dinov2-small", text, 224).digest() != key.digest()
    other = tmp_path / "other"
    write_toy_dataset(other, episodes=2, frames=16)
    assert fc.CacheKey.for_dataset(other, vision, text, 224).dataset != key.dataset


def test_interrupted_build_is_never_trusted(dataset_copy, tiny_backbones, monkeypatch):
    repo_id, root = dataset_copy
    vision, text = (str(p) for p in tiny_backbones)
    key = fc.CacheKey.for_dataset(root, vision, text, 224)

    def crash(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(fc, "save_file", crash)
    with pytest.raises(KeyboardInterrupt):
        fc.build_cache(root, repo_id, vision, text)
    assert fc.load_cache(root, key) is None  # nothing half-written is picked up
    monkeypatch.undo()
    cache = fc.build_cache(root, repo_id, vision, text)
    assert cache.frames["observation.images.reference"].shape[0] == 48
    assert fc.load_cache(root, key) is not None


def test_a_damaged_or_non_finite_cache_is_rebuilt(dataset_copy, tiny_backbones, caplog):
    """A truncated features file or NaN rows are never trained on: the entry is built again, with a warning."""
    from safetensors.torch import load_file, save_file

    repo_id, root = dataset_copy
    vision, text = (str(p) for p in tiny_backbones)
    key = fc.CacheKey.for_dataset(root, vision, text, 224)
    clean = fc.build_cache(root, repo_id, vision, text)
    path = key.entry(root) / "features.safetensors"
    tensors = load_file(path)
    tensors["observation.images.front"][20] = float("nan")  # episode 1 (16 frames each), frame 4
    save_file(tensors, path)
    with caplog.at_level("WARNING"):
        assert fc.load_cache(root, key) is None
    assert "episode 1 frame 4" in caplog.text
    path.write_bytes(path.read_bytes()[:100])  # truncated
    assert fc.load_cache(root, key) is None
    again = fc.build_cache(root, repo_id, vision, text)
    assert torch.equal(again.frames["observation.images.front"], clean.frames["observation.images.front"])


def test_non_finite_features_from_the_frames_name_them(dataset_copy, tiny_backbones, monkeypatch):
    repo_id, root = dataset_copy
    vision, text = (str(p) for p in tiny_backbones)
    real = fc.FeatureCache

    def poisoned(frames, tasks, start, end):
        frames = {k: v.clone() for k, v in frames.items()}
        frames["observation.images.reference"][33] = float("inf")  # episode 2, frame 1
        return real(frames, tasks, start, end)

    monkeypatch.setattr(fc, "FeatureCache", poisoned)
    with pytest.raises(ValueError, match="observation.images.reference: episode 2 frame 1"):
        fc.build_cache(root, repo_id, vision, text)


def test_a_dataset_with_non_finite_actions_is_refused_before_training(dataset_copy, tiny_backbones):
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from lerobot_flowdit.dataset_checks import non_finite_actions

    repo_id, root = dataset_copy
    meta = LeRobotDataset(repo_id, root=root).meta
    assert non_finite_actions(root) == []
    path = next((root / "data").rglob("*.parquet"))
    table = pq.read_table(path)
    actions = np.asarray(table.column("action").combine_chunks().flatten()).reshape(table.num_rows, 3).copy()
    actions[3, 0], actions[-1, 2] = np.nan, np.inf
    column = pa.FixedSizeListArray.from_arrays(pa.array(actions.ravel(), pa.float32()), 3)
    pq.write_table(table.set_column(table.schema.get_field_index("action"), "action", column), path)
    episodes, frames = table.column("episode_index").to_numpy(), table.column("frame_index").to_numpy()
    expected = [(int(episodes[i]), int(frames[i])) for i in (3, table.num_rows - 1)]
    assert non_finite_actions(root) == expected
    with pytest.raises(ValueError, match=f"episode {expected[0][0]} frame {expected[0][1]}"):
        FlowDiTPolicy(tiny_config(tiny_backbones), dataset_meta=meta)


def test_a_deleted_video_is_named_before_any_cache_is_built(dataset_copy, tiny_backbones):
    from lerobot_flowdit.dataset_checks import missing_files
    from lerobot_flowdit.frame_cache import build_frame_cache

    repo_id, root = dataset_copy
    assert missing_files(root, repo_id) == []
    video = sorted((root / "videos").rglob("*.mp4"))[0]
    video.unlink()
    name = str(video.relative_to(root))
    assert missing_files(root, repo_id) == [name]
    vision, text = tiny_backbones
    with pytest.raises(FileNotFoundError, match=f"lacks 1 file.*{name}.*copy them back or rebuild"):
        fc.build_cache(root, repo_id, str(vision), str(text))
    with pytest.raises(FileNotFoundError, match=name):
        build_frame_cache(root, repo_id, 32)
    assert not (root / fc.CACHE_DIR).exists()
