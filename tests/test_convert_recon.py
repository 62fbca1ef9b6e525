"""RECON converter on small HDF5 files written here (real JPEG bytes), including broken ones."""

from __future__ import annotations

import json
import multiprocessing
import os
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from actionnav import schema
from actionnav.datasets import convert_recon
from actionnav.datasets.convert_common import ResampleSpec, VelocityLimits, build_episode, output_times

V, W = 1.0, 0.4  # m/s, rad/s -> normalised 0.5, 0.1 with the Jackal limits (2.0, 4.0)


def write_recon(path: Path, n: int = 20, rate: float = 5.0, commands: bool = True,
                collision_at: int | None = None, gap_after: int | None = None) -> None:
    t = np.arange(n) / rate
    if gap_after is not None:
        t[gap_after:] += 2.0  # a 2 s hole in the recording
    yaw = W * np.arange(n) / rate
    step = V / rate
    x = np.concatenate([[0.0], np.cumsum(step * np.cos(yaw[:-1]))])
    y = np.concatenate([[0.0], np.cumsum(step * np.sin(yaw[:-1]))])
    with h5py.File(path, "w") as f:
        images = f.create_dataset("images/rgb_left", (n,), dtype=h5py.vlen_dtype(np.uint8))
        for i in range(n):
            ok, buf = cv2.imencode(".jpg", np.full((128, 160, 3), 10 * i % 250, np.uint8))
            assert ok
            images[i] = buf.reshape(-1)
        f["jackal/position"] = np.stack([x, y, np.zeros(n)], axis=1).astype(np.float32)
        f["jackal/yaw"] = yaw.astype(np.float32)
        if commands:
            f["commands/linear_velocity"] = np.full(n, V, np.float32)
            f["commands/angular_velocity"] = np.full(n, W, np.float32)
        collision = np.zeros(n, bool)
        if collision_at is not None:
            collision[collision_at] = True
        f["collision/any"] = collision
        if gap_after is not None:
            f["timestamps"] = t


@pytest.fixture()
def recon_src(tmp_path: Path) -> Path:
    src = tmp_path / "recon"
    src.mkdir()
    write_recon(src / "a_gap.h5", gap_after=12)  # -> 2 episodes: 12 and 8 samples
    write_recon(src / "b_collision.h5", commands=False, collision_at=10)  # -> 2 episodes, odometry
    (src / "c_garbage.h5").write_bytes(np.random.default_rng(0).bytes(4096))
    write_recon(tmp_path / "full.h5")
    data = (tmp_path / "full.h5").read_bytes()
    (src / "d_truncated.h5").write_bytes(data[: len(data) // 2])
    with h5py.File(src / "e_lengths.h5", "w") as f:
        f.create_dataset("images/rgb_left", (5,), dtype=h5py.vlen_dtype(np.uint8))
        f["jackal/position"] = np.zeros((4, 3), np.float32)
        f["jackal/yaw"] = np.zeros(5, np.float32)
    return src


def frames_of(n_samples: int, rate: float, fps: float) -> int:
    return int(np.floor((n_samples - 1) / rate * fps + 1e-6)) + 1


def load(out: Path):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset("local/recon", root=out, video_backend="pyav")


def test_frames_follow_one_dtype_range_and_layout_rule() -> None:
    """Float frames in [0, 1] are scaled (not cast to black), grey is repeated, the rest is refused by name."""
    from actionnav.datasets.convert_common import SourceError, as_rgb_uint8, square_frame

    rgb = np.random.default_rng(0).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    np.testing.assert_array_equal(as_rgb_uint8(rgb.astype(np.float32) / 255.0), rgb)
    np.testing.assert_array_equal(as_rgb_uint8(rgb.astype(np.float64)), rgb)
    grey = as_rgb_uint8(rgb[..., 0])
    assert grey.shape == (6, 8, 3) and (grey == rgb[..., :1]).all()
    assert as_rgb_uint8(np.dstack([rgb, rgb[..., :1]])).shape == (6, 8, 3)  # alpha dropped
    assert square_frame(rgb.astype(np.float32) / 255.0, 4, "crop").mean() > 20  # not black
    for bad, message in ((rgb.transpose(2, 0, 1), "channel-first"), (rgb.astype(np.uint16), "dtype uint16"),
                         (np.full((6, 8, 3), np.nan, np.float32), "NaN"), (rgb * 2.0, "expected \\[0, 1\\]")):
        with pytest.raises(SourceError, match=message):
            as_rgb_uint8(bad)


def test_resampling_counts_and_hold() -> None:
    t = np.arange(10) / 5.0  # 5 Hz, 1.8 s
    assert len(output_times(0.0, t[-1], 10)) == 19  # 5 Hz -> 10 Hz doubles the samples (minus one)
    assert len(output_times(0.0, 2.9, 10)) == 30
    pose = np.stack([t, np.zeros(10), np.zeros(10), np.zeros(10)], axis=1)
    vel = np.stack([np.arange(10.0) / 10, np.zeros(10), np.zeros(10)], axis=1)
    frames = [np.full((8, 8, 3), i, np.uint8) for i in range(10)]
    ep, clipped = build_episode(t, pose, vel, lambda i: frames[i], ResampleSpec(fps=10, image_size=16),
                                VelocityLimits(1.0, 1.0, 1.0), "go", lateral=True, info={})
    assert ep is not None and len(ep) == 19 and clipped == 0
    np.testing.assert_allclose(ep.state[:, 0], np.arange(19) / 10, atol=1e-6)  # linear pose
    np.testing.assert_allclose(ep.action[::2, 0], np.arange(10) / 10, atol=1e-6)  # held commands
    np.testing.assert_allclose(ep.action[1::2, 0], np.arange(9) / 10, atol=1e-6)
    assert ep.frames.shape == (19, 16, 16, 3)


def test_convert_recon(recon_src: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert convert_recon.main(["--src", str(recon_src), "--out", str(out), "--source-rate", "5"]) == 0
    summary = json.loads((tmp_path / "out.convert" / "summary.json").read_text())
    reasons = {s["source"]: s["reason"] for s in summary["skipped"]}
    assert set(reasons) == {"c_garbage.h5", "d_truncated.h5", "e_lengths.h5"}
    assert "not a readable HDF5 file" in reasons["c_garbage.h5"]
    assert "truncated" in reasons["d_truncated.h5"]
    assert "differ in length" in reasons["e_lengths.h5"] and "jackal/position': 4" in reasons["e_lengths.h5"]

    ds = load(out)
    lengths = [frames_of(12, 5, 10), frames_of(8, 5, 10), frames_of(10, 5, 10), frames_of(9, 5, 10)]
    assert ds.fps == schema.FPS and ds.meta.robot_type == "jackal"
    assert ds.num_episodes == 4 and ds.num_frames == sum(lengths) == summary["frames_written"]
    assert list(ds.meta.episodes["length"]) == lengths
    item = ds[0]
    assert item[schema.LIVE_IMAGE].shape == item[schema.REFERENCE_IMAGE].shape == (3, 224, 224)
    assert item[schema.STATE].shape == (4,) and item[schema.ACTION].shape == (3,)
    actions = np.stack([ds.hf_dataset[i][schema.ACTION].numpy() for i in range(ds.num_frames)])
    assert np.abs(actions).max() <= 1.0
    cmd = actions[: lengths[0] + lengths[1]]  # episodes from commands: exact V / 2.0, 0, W / 4.0
    np.testing.assert_allclose(cmd, np.tile([0.5, 0.0, 0.1], (len(cmd), 1)), atol=1e-6)
    odo = actions[lengths[0] + lengths[1]:]  # from odometry: chord of the arc, ~0.1% below the command
    np.testing.assert_allclose(odo[:, 0], 0.5, atol=2e-3)
    np.testing.assert_allclose(odo[:, 2], 0.1, atol=1e-4)

    side = json.loads((out / schema.SIDECAR_FILE).read_text())
    assert side["limits"]["x.vel"]["max"] == 2.0 and side["limits"]["theta.vel"]["max"] == 4.0
    assert [e["source_file"] for e in side["episodes"]] == ["a_gap.h5"] * 2 + ["b_collision.h5"] * 2
    assert side["episodes"][1]["source_frames"] == [12, 19]  # second segment starts after the gap
    assert side["episodes"][3]["source_frames"] == [11, 19]  # the collision sample is dropped


def _crashing_run(src: str, out: str, hard: bool, after: int) -> None:
    """Run the converter, dying right after the `after`-th save_episode (before any bookkeeping)."""
    from lerobot.datasets import LeRobotDataset

    original = LeRobotDataset.save_episode
    calls = {"n": 0}

    def save_then_die(self, *args, **kwargs):
        original(self, *args, **kwargs)
        calls["n"] += 1
        if calls["n"] == after:
            if hard:
                os._exit(17)  # SIGKILL-like: no finally, no finalize()
            raise KeyboardInterrupt

    LeRobotDataset.save_episode = save_then_die
    try:
        convert_recon.main(["--src", src, "--out", out, "--source-rate", "5", "--checkpoint-every", "1"])
    finally:
        LeRobotDataset.save_episode = original


def _check_resumed(src: Path, out: Path) -> None:
    assert convert_recon.main(["--src", str(src), "--out", str(out), "--source-rate", "5"]) == 0
    ds = load(out)
    side = json.loads((out / schema.SIDECAR_FILE).read_text())
    keys = [(e["source_file"], e["segment"]) for e in side["episodes"]]
    assert len(keys) == len(set(keys)) == ds.num_episodes == 4  # no duplicates, nothing missing
    assert [e["episode_index"] for e in side["episodes"]] == list(range(4))
    assert list(ds.meta.episodes["episode_index"]) == list(range(4))
    assert len(ds.hf_dataset) == ds.num_frames == sum(e["length"] for e in side["episodes"])
    assert ds[ds.num_frames - 1][schema.LIVE_IMAGE].shape == (3, 224, 224)  # last video readable


def test_resume_after_exception_between_save_and_ledger(recon_src: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        _crashing_run(str(recon_src), str(out), hard=False, after=3)  # inside b_collision.h5
    ledger = json.loads((tmp_path / "out.convert" / "ledger.json").read_text())
    assert list(ledger["committed"]["sources"]) == ["a_gap.h5"] and ledger["committed"]["total_episodes"] == 2
    _check_resumed(recon_src, out)


def test_a_resume_with_other_settings_is_refused_naming_them(recon_src: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        _crashing_run(str(recon_src), str(out), hard=False, after=1)
    for flag, value, name in (("--source-rate", "4", "settings.source_rate"), ("--resize", "letterbox", "settings.resize"),
                              ("--instruction", "Go to the tree", "settings.instruction")):
        with pytest.raises(ValueError, match=rf"{name}: .* -> .*pick a new --out"):
            convert_recon.main(["--src", str(recon_src), "--out", str(out), "--source-rate", "5", flag, value])
    _check_resumed(recon_src, out)  # the first run's settings still resume


@pytest.mark.slow
def test_resume_after_hard_kill(recon_src: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = multiprocessing.get_context("spawn").Process(target=_crashing_run, args=(str(recon_src), str(out), True, 3))
    proc.start()
    proc.join(120)
    assert proc.exitcode == 17
    _check_resumed(recon_src, out)
