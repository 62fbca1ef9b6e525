"""Mapping step of the `lerobot/berkeley_gnm_recon` converter on a tiny fake v3 dataset with motor_* names."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from actionnav import schema
from actionnav.datasets import recon_hub

YAW = 0.3
STEP = 0.3  # m per 1/3 s -> 0.9 m/s -> 0.45 of the Jackal's 2.0 m/s


def make_fake_hub(root: Path, yaw_is_yaw: bool = True) -> None:
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    motor = lambda n: [f"motor_{i}" for i in range(n)]  # noqa: E731
    features = {
        "observation.images.image": {"dtype": "video", "shape": (120, 160, 3), "names": ["height", "width", "channel"]},
        "observation.state": {"dtype": "float32", "shape": (3,), "names": motor(3)},
        "action": {"dtype": "float32", "shape": (2,), "names": motor(2)},
    }
    ds = LeRobotDataset.create("lerobot/berkeley_gnm_recon", fps=3, features=features, root=root,
                               robot_type="jackal", use_videos=True, video_backend="pyav",
                               rgb_encoder=RGBEncoderConfig(vcodec="libsvtav1"))
    try:
        for ep in range(2):
            for i in range(7):
                d = STEP * i
                yaw = YAW if yaw_is_yaw else 2.5
                state = np.array([ep + d * np.cos(YAW), d * np.sin(YAW), yaw], np.float32)
                ds.add_frame({"observation.images.image": np.full((120, 160, 3), 30 * i, np.uint8),
                              "observation.state": state, "action": np.array([STEP, 0.0], np.float32),
                              "task": "" if ep == 0 else "follow the trail"})
            ds.save_episode(parallel_encoding=False)
    finally:
        ds.finalize()


def test_recon_hub_mapping(tmp_path: Path) -> None:
    src, out = tmp_path / "hub", tmp_path / "out"
    make_fake_hub(src)
    assert recon_hub.main(["--src", str(src), "--out", str(out)]) == 0
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/recon_hub", root=out, video_backend="pyav")
    assert ds.fps == 10 and list(ds.meta.episodes["length"]) == [21, 21]  # 3 fps, 2 s -> 10 fps
    actions = np.stack([ds.hf_dataset[i][schema.ACTION].numpy() for i in range(ds.num_frames)])
    np.testing.assert_allclose(actions, np.tile([0.45, 0.0, 0.0], (42, 1)), atol=1e-5)
    np.testing.assert_allclose(ds.hf_dataset[20][schema.STATE].numpy(),
                               [1.8 * np.cos(YAW), 1.8 * np.sin(YAW), 0.0, YAW], atol=1e-5)
    assert ds[0]["task"] == recon_hub.DEFAULT_INSTRUCTION and ds[21]["task"] == "follow the trail"
    assert ds[0][schema.REFERENCE_IMAGE].shape == (3, 224, 224)
    side = json.loads((out / schema.SIDECAR_FILE).read_text())
    assert side["settings"]["source_fps"] == 3 and side["episodes"][1]["hub_episode_index"] == 1


def test_recon_hub_rejects_other_layout(tmp_path: Path) -> None:
    src = tmp_path / "hub"
    make_fake_hub(src, yaw_is_yaw=False)
    with pytest.raises(recon_hub.LayoutError, match="moving steps go the way observation.state"):
        recon_hub.main(["--src", str(src), "--out", str(tmp_path / "out")])
    with pytest.raises(recon_hub.LayoutError, match="cannot read indices"):
        recon_hub.main(["--src", str(src), "--out", str(tmp_path / "out"), "--state-indices", "0,1,5"])
