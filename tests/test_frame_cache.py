"""Frame cache: the flow CNN's pixels by frame index, same condition as decoding, keyed, crash safe."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps

from actionnav import schema
from lerobot_flowdit import feature_cache, frame_cache
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.processor_flowdit import make_flowdit_pre_post_processors
from tests.helpers import tiny_config, write_toy_dataset


@pytest.fixture()
def dataset_copy(toy_dataset, tmp_path):
    repo_id, root = toy_dataset
    dst = tmp_path / "toy_nav"
    shutil.copytree(root, dst, ignore=shutil.ignore_patterns(feature_cache.CACHE_DIR, frame_cache.CACHE_DIR))
    return repo_id, dst


def _batch(dataset, cfg, meta, indices):
    pre, _ = make_flowdit_pre_post_processors(cfg, dataset_stats=meta.stats)
    items = [dataset[i] for i in indices]
    return pre(torch.utils.data.default_collate(items))


def test_cached_frames_give_the_condition_of_decoded_windows(dataset_copy, tiny_backbones):
    repo_id, root = dataset_copy
    meta = LeRobotDataset(repo_id, root=root).meta
    both = tiny_config(tiny_backbones, use_feature_cache=True, use_frame_cache=True, closed_loop=True)
    plain = tiny_config(tiny_backbones, closed_loop=True)
    assert both.observation_delta_indices is None  # the dataset loads no window any more
    torch.manual_seed(0)
    cached = FlowDiTPolicy(both, dataset_meta=meta).eval()
    assert cached.model.frames is not None
    reference = FlowDiTPolicy(plain).eval()
    reference.load_state_dict(cached.state_dict())
    indices = [0, 7, 15, 16, 30, 47]  # episode starts and ends: the window clamps like LeRobot's padding
    slim = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(both, meta))
    windowed = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(plain, meta))
    assert slim[0][schema.REFERENCE_IMAGE].ndim == 3 and windowed[0][schema.REFERENCE_IMAGE].ndim == 4
    with torch.no_grad():
        a = cached.model.window_parts(_batch(slim, both, meta, indices))
        b = reference.model.window_parts(_batch(windowed, plain, meta, indices))
    for name, x, y in zip(("goal vision", "observation vision", "language"), a[::2] + a[3:], b[::2] + b[3:], strict=True):
        assert torch.allclose(x, y, atol=1e-4), name
    flow_error = (a[1] - b[1]).norm(dim=1) / b[1].norm(dim=1)
    assert flow_error.max() < 0.02, flow_error  # uint8 rounding of the small frames only


def test_training_step_from_both_caches(dataset_copy, tiny_backbones):
    repo_id, root = dataset_copy
    meta = LeRobotDataset(repo_id, root=root).meta
    cfg = tiny_config(tiny_backbones, use_feature_cache=True, use_frame_cache=True, closed_loop=True)
    dataset = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    policy = FlowDiTPolicy(cfg, dataset_meta=meta).train()
    loss, _ = policy.forward(_batch(dataset, cfg, meta, [1, 2, 20, 40]))
    loss.backward()
    assert torch.isfinite(loss)
    assert all(p.grad is not None for p in policy.model.flow.cnn.parameters() if p.requires_grad)


def test_frames_match_the_inference_resize(dataset_copy):
    repo_id, root = dataset_copy
    cache = frame_cache.build_frame_cache(root, repo_id, 32)
    assert cache.frames[schema.LIVE_IMAGE].shape == (48, 3, 32, 32)
    assert cache.frames[schema.LIVE_IMAGE].dtype == np.uint8
    frame = LeRobotDataset(repo_id, root=root)[17][schema.REFERENCE_IMAGE]  # (3, 224, 224) in [0, 1]
    expected = frame_cache.small_frames(frame[None], 32)[0]
    got = torch.from_numpy(np.asarray(cache.frames[schema.REFERENCE_IMAGE][17]))
    assert (got.int() - expected.int()).abs().max() <= 1


def test_key_and_interrupted_build(dataset_copy, tmp_path, monkeypatch):
    repo_id, root = dataset_copy
    key = frame_cache.FrameCacheKey.for_dataset(root, 32)
    assert frame_cache.FrameCacheKey.for_dataset(root, 64).digest() != key.digest()
    other = tmp_path / "other"
    write_toy_dataset(other, episodes=2, frames=16)
    assert frame_cache.FrameCacheKey.for_dataset(other, 32).dataset != key.dataset

    def crash(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(frame_cache.np, "save", crash)  # dies after the frames, before the manifest
    with pytest.raises(KeyboardInterrupt):
        frame_cache.build_frame_cache(root, repo_id, 32)
    assert frame_cache.load_frame_cache(root, key) is None
    assert not list((root / frame_cache.CACHE_DIR).glob("*.tmp-*"))  # no half-built folder left behind
    monkeypatch.undo()
    assert frame_cache.build_frame_cache(root, repo_id, 32).episode_to.tolist() == [16, 32, 48]


def test_frame_cache_needs_the_feature_cache(tiny_backbones):
    with pytest.raises(ValueError, match="use_feature_cache"):
        tiny_config(tiny_backbones, use_frame_cache=True)


def test_bf16_autocast_loss_matches_fp32(dataset_copy, tiny_backbones):
    """`--policy.use_amp=true` trains under autocast: the loss on the same batch and noise stays close."""
    repo_id, root = dataset_copy
    meta = LeRobotDataset(repo_id, root=root).meta
    cfg = tiny_config(tiny_backbones, use_feature_cache=True, use_frame_cache=True, closed_loop=True)
    dataset = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    policy = FlowDiTPolicy(cfg, dataset_meta=meta).train()
    with torch.no_grad():  # leave the zero init so every layer contributes
        for p in policy.parameters():
            p.add_(0.05 * torch.randn_like(p))
    batch = _batch(dataset, cfg, meta, [3, 9, 22, 41])
    losses = []
    for amp in (False, True):
        torch.manual_seed(0)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            loss, _ = policy.forward(batch)
        loss.backward()
        losses.append(loss.item())
    assert all(np.isfinite(losses))
    assert abs(losses[1] - losses[0]) < 0.03 * losses[0], losses


def test_bf16_is_native_only_with_bf16_instructions(monkeypatch):
    """The demo turns bf16 autocast on only where the CPU has AMX or AVX-512 BF16; elsewhere it is emulated."""
    from lerobot_flowdit import hardware

    for flags, native in ((frozenset({"avx2", "fma"}), False), (frozenset({"avx512f", "amx_bf16"}), True),
                          (frozenset({"avx512_bf16"}), True), (frozenset(), False)):
        monkeypatch.setattr(hardware, "cpu_flags", lambda flags=flags: flags)
        assert hardware.native_bf16("cpu") is native, flags
    assert hardware.native_bf16("meta") is False


def test_episodes_are_decoded_one_at_a_time(monkeypatch):
    # a merged dataset keeps every episode in one video file: decoding it whole ran the 1050-episode build OOM
    pulled = []

    def fake_decode(path, lo, hi):
        for j in range(12):
            pulled.append(j)
            yield np.full((2, 2, 3), j, dtype=np.uint8)

    monkeypatch.setattr(frame_cache, "_decode_file", fake_decode)
    spans = [(6, 4, 9), (0, 3, 7), (3, 3, 8)]  # (first frame in the file, length, episode), out of order
    got = []
    for ep, chunk in frame_cache._episode_frames("f.mp4", spans, 0.0, 1.0):
        got.append((ep, [int(c[0, 0, 0]) for c in chunk], len(pulled)))
    assert [(ep, frames) for ep, frames, _ in got] == [(7, [0, 1, 2]), (8, [3, 4, 5]), (9, [6, 7, 8, 9])]
    assert [n for _, _, n in got] == [3, 6, 10]  # nothing decoded ahead of the episode handed over

    with pytest.raises(ValueError, match="episode 9 has 8 frames but 6 were decoded"):
        list(frame_cache._episode_frames("f.mp4", [(0, 6, 8), (6, 8, 9)], 0.0, 1.0))
    with pytest.raises(ValueError, match="overlap"):
        list(frame_cache._episode_frames("f.mp4", [(0, 4, 1), (2, 4, 2)], 0.0, 1.0))
