"""Humanoid converter on a robomimic-style HDF5 and a folder layout written here, with broken inputs."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import h5py
import numpy as np

from actionnav import schema
from actionnav.datasets import convert_humanoid

VEL = np.array([0.5, 0.25, -0.5])  # m/s, m/s, rad/s -> (0.5, 0.5, -0.5) with the G1 limits (1.0, 0.5, 1.0)


def _frames(n: int, h: int = 96, w: int = 128) -> np.ndarray:
    return np.stack([np.full((h, w, 3), 8 * i % 250, np.uint8) for i in range(n)])


def write_robomimic(path: Path) -> None:
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["fps"] = 20.0
        d0 = data.create_group("demo_0")  # 21 samples at 20 Hz -> 1 s -> 11 frames; yaw from quaternion
        d0.attrs["instruction"] = "Walk to the red door."
        d0["actions"] = np.tile(VEL, (21, 1)).astype(np.float32)
        d0["obs/front_rgb"] = _frames(21)
        d0["obs/root_pos_w"] = np.stack([np.arange(21) * 0.025, np.zeros(21), np.full(21, 0.8)], 1)
        half = np.linspace(0, -0.5, 21) / 2  # yaw 0 .. -0.5 rad
        d0["obs/root_quat_w"] = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], 1)
        d0["obs/joint_pos"] = np.zeros((21, 29), np.float32)
        d1 = data.create_group("demo_1")  # no pose: dead-reckoned
        d1["actions"] = np.tile(VEL, (11, 1)).astype(np.float32)
        d1["obs/front_rgb"] = _frames(11)
        d2 = data.create_group("demo_2")  # truncated recording: fewer frames than actions
        d2["actions"] = np.tile(VEL, (11, 1)).astype(np.float32)
        d2["obs/front_rgb"] = _frames(7)


def write_folder_episode(folder: Path, n: int, gap_after: int | None = None, corrupt_frame: int | None = None,
                         instruction: str = "Turn left at the shelf.") -> None:
    (folder / "frames").mkdir(parents=True)
    t = np.arange(n) / 10.0
    if gap_after is not None:
        t[gap_after:] += 1.0
    for i, img in enumerate(_frames(n, 120, 160)):
        path = folder / "frames" / f"{i:06d}.png"
        if i == corrupt_frame:
            path.write_bytes(b"\x89PNG garbage")
        else:
            cv2.imwrite(str(path), img)
    rows = ["timestamp,vx,vy,omega,x,y,z,yaw"] + [
        f"{t[i]:.3f},{VEL[0]},{VEL[1]},{VEL[2]},{0.05 * i},0.0,0.0,{-0.05 * i}" for i in range(n)
    ]
    (folder / "velocities.csv").write_text("\n".join(rows) + "\n")
    (folder / "instruction.txt").write_text(instruction + "\n")


def _load(out: Path, repo_id: str = "local/humanoid"):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset(repo_id, root=out, video_backend="pyav")


def _actions(ds) -> np.ndarray:
    return np.stack([ds.hf_dataset[i][schema.ACTION].numpy() for i in range(ds.num_frames)])


def test_convert_robomimic(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    write_robomimic(src / "g1_demos.hdf5")
    (src / "zz_corrupt.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 100)  # signature, no body
    out = tmp_path / "out"
    assert convert_humanoid.main(["--src", str(src), "--out", str(out), "--layout", "robomimic",
                                  "--split", "train", "--workers", "2"]) == 0
    summary = json.loads((tmp_path / "out.convert" / "summary.json").read_text())
    reasons = {s["source"]: s["reason"] for s in summary["skipped"]}
    assert set(reasons) == {"g1_demos.hdf5:demo_2", "zz_corrupt.hdf5"}
    assert reasons["g1_demos.hdf5:demo_2"] == "data/demo_2/obs/front_rgb has 7 frames but actions has 11 rows"
    assert "not a readable HDF5 file" in reasons["zz_corrupt.hdf5"]

    ds = _load(out)
    assert ds.fps == 10 and ds.meta.robot_type == "unitree_g1"
    assert list(ds.meta.episodes["length"]) == [11, 6]  # 20 Hz source -> 10 Hz
    np.testing.assert_allclose(_actions(ds), np.tile([0.5, 0.5, -0.5], (17, 1)), atol=1e-6)
    first = ds.hf_dataset[10][schema.STATE].numpy()  # end of demo_0: x 0.5 m, z 0.8 m, yaw -0.5 rad
    np.testing.assert_allclose(first, [0.5, 0.0, 0.8, -0.5], atol=1e-5)
    assert ds[0]["task"] == "Walk to the red door." and ds[11]["task"] == convert_humanoid.DEFAULT_INSTRUCTION
    assert ds[0][schema.LIVE_IMAGE].shape == (3, 224, 224)
    side = json.loads((out / schema.SIDECAR_FILE).read_text())
    assert side["splits"] == {"train": [0, 1]} and side["limits"]["y.vel"]["max"] == 0.5
    assert side["episodes"][0]["camera_key"] == "front_rgb"
    assert side["episodes"][1]["state_source"] == "integrated from actions"


def test_convert_folder_and_resume(tmp_path: Path) -> None:
    src = tmp_path / "episodes"
    write_folder_episode(src / "ep_000", 16, gap_after=8)  # split: 8 + 8 samples at 10 Hz
    write_folder_episode(src / "ep_001", 10, corrupt_frame=4)
    write_folder_episode(src / "ep_002", 6, instruction="Stop at the chair.")
    out = tmp_path / "out"
    args = ["--src", str(src), "--out", str(out), "--layout", "folder", "--repo-id", "local/g1_folder"]
    assert convert_humanoid.main(args) == 0
    summary = json.loads((tmp_path / "out.convert" / "summary.json").read_text())
    assert summary["skipped"] == [{"source": "ep_001", "reason": "frames/000004.png is not a decodable image"}]
    ds = _load(out, "local/g1_folder")
    assert list(ds.meta.episodes["length"]) == [8, 8, 6]
    np.testing.assert_allclose(_actions(ds), np.tile([0.5, 0.5, -0.5], (22, 1)), atol=1e-6)
    np.testing.assert_allclose(ds.hf_dataset[9][schema.STATE].numpy(), [0.45, 0, 0, -0.45], atol=1e-5)
    assert ds[16]["task"] == "Stop at the chair."

    # Fix the broken episode and rerun: only it is converted, appended after the committed ones.
    cv2.imwrite(str(src / "ep_001" / "frames" / "000004.png"), _frames(1, 120, 160)[0])
    assert convert_humanoid.main(args) == 0
    summary = json.loads((tmp_path / "out.convert" / "summary.json").read_text())
    assert summary["sources_already_done"] == 2 and summary["episodes_written"] == 1 and not summary["skipped"]
    ds = _load(out, "local/g1_folder")
    assert list(ds.meta.episodes["length"]) == [8, 8, 6, 10]
    side = json.loads((out / schema.SIDECAR_FILE).read_text())
    assert [e["source_file"] for e in side["episodes"]] == ["ep_000", "ep_000", "ep_002", "ep_001"]
    assert ds[ds.num_frames - 1][schema.LIVE_IMAGE].shape == (3, 224, 224)
