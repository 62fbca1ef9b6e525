"""Test data builders that need no simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature

from actionnav import schema


def toy_frames(n: int, size: int = schema.IMAGE_SIZE, shift: int = 3, seed: int = 0) -> np.ndarray:
    """(n, size, size, 3) uint8 frames of a textured wall sliding sideways: a stand-in ego-motion."""
    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 255, size=(size, size * 3, 3), dtype=np.uint8)
    return np.stack([texture[:, i * shift : i * shift + size] for i in range(n)])


def write_toy_dataset(root: Path, episodes: int = 3, frames: int = 16) -> None:
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset.create(
        "local/toy_nav", fps=schema.FPS, features=schema.dataset_features(), root=root, robot_type="g1",
        use_videos=True,
    )
    try:
        for ep in range(episodes):
            video = toy_frames(frames, seed=ep)
            turn = 0.5 if ep % 2 else -0.5
            for i in range(frames):
                ds.add_frame(
                    {
                        schema.LIVE_IMAGE: video[i],
                        schema.REFERENCE_IMAGE: video[i],
                        schema.STATE: np.array([0.1 * i, 0.0, 1.2, turn * i * 0.1], dtype=np.float32),
                        schema.ACTION: np.array([0.6, 0.0, turn], dtype=np.float32),
                        "task": "turn left at the shelf" if ep % 2 else "turn right at the door",
                    }
                )
            ds.save_episode()
    finally:
        ds.finalize()


def policy_features() -> tuple[dict, dict]:
    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, schema.IMAGE_SIZE, schema.IMAGE_SIZE))
    inputs = {
        schema.LIVE_IMAGE: image,
        schema.REFERENCE_IMAGE: image,
        schema.STATE: PolicyFeature(type=FeatureType.STATE, shape=(4,)),
    }
    return inputs, {schema.ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,))}


def tiny_config(backbones, **overrides):
    from lerobot_flowdit.configuration_flowdit import FlowDiTConfig

    vision, text = backbones
    inputs, outputs = policy_features()
    kwargs = dict(
        vision_backbone=str(vision), text_encoder=str(text), model_preset="tiny", device="cpu",
        input_features=inputs, output_features=outputs, flow_image_size=32,
    )
    kwargs.update(overrides)
    return FlowDiTConfig(**kwargs)


def window_batch(batch_size: int = 2, seed: int = 0, k: int = 5) -> dict[str, torch.Tensor]:
    """A preprocessed dataset-style batch: (B, K, 3, S, S) windows, tokens and an action block."""
    from lerobot_flowdit.encoders import prepare_frames

    g = torch.Generator().manual_seed(seed)
    frames = torch.from_numpy(np.stack([toy_frames(k, seed=seed + b) for b in range(batch_size)]))
    window = prepare_frames(frames.float(), schema.IMAGE_SIZE)  # (B, K, 3, S, S)
    return {
        schema.REFERENCE_IMAGE: window,
        schema.LIVE_IMAGE: window.clone(),
        schema.ACTION: torch.rand(batch_size, 8, 3, generator=g) * 2 - 1,
        "action_is_pad": torch.zeros(batch_size, 8, dtype=torch.bool),
        "observation.language.tokens": torch.randint(4, 60, (batch_size, 77), generator=g),
        "observation.language.attention_mask": torch.ones(batch_size, 77, dtype=torch.long),
    }


def save_tiny_checkpoint(backbones, path: Path, **overrides) -> Path:
    """A random tiny FlowDiT with its processors, saved like a lerobot-train checkpoint."""
    from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
    from lerobot_flowdit.processor_flowdit import make_flowdit_pre_post_processors

    cfg = tiny_config(backbones, **overrides)
    torch.manual_seed(0)
    policy = FlowDiTPolicy(cfg)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.02 * torch.randn_like(p))
    stats = {schema.ACTION: {"min": torch.tensor([-1.0, -1.0, -1.0]), "max": torch.tensor([1.0, 1.0, 1.0])}}
    pre, post = make_flowdit_pre_post_processors(cfg, dataset_stats=stats)
    policy.save_pretrained(path)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return path


def write_bad_inputs(root: Path, photo: Path) -> dict[str, Path]:
    """One file per kind of bad input of the second robustness round (images, memories, configs, task files),
    written into `root`; shared by the CLI tests and `scripts/probes.py`."""
    import json

    import cv2

    files: dict[str, Path] = {"truncated.jpg": root / "truncated.jpg", "tiny.png": root / "tiny.png"}
    _, jpeg = cv2.imencode(".jpg", cv2.imread(str(photo)))
    files["truncated.jpg"].write_bytes(jpeg.tobytes()[: len(jpeg) // 2])
    cv2.imwrite(str(files["tiny.png"]), np.zeros((1, 1, 3), np.uint8))
    texts = {
        "empty.json": "", "truncated.json": '{"version": 2, "pairings": {"g1"', "object.json": "{}", "list.json": "[]",
        "newer.json": '{"version": 99}',
        "nan.json": '{"version": 2, "calibration": {"g1": {"distance": {"sum_log": NaN, "sum_sq": 0, "n": 1}}}}',
        "more.json": '{"version": 2, "pairings": {"g1": {"sim": {"attempts": 1, "passes": 4}}}}',
        "unknown.yaml": "taus: 80\n", "toplist.yaml": "- tau\n- 80\n", "tau.yaml": "tau: high\n",
        "string.yaml": "generators: egomotion\n",
        "emb.jsonl": json.dumps({"instruction": "walk forward", "embodiment": "tank", "image": "p.png"}) + "\n",
        "noimage.jsonl": json.dumps({"instruction": "walk forward", "embodiment": "g1"}) + "\n",
        "twice.jsonl": "".join(json.dumps({"task_id": "a", "instruction": f"walk {w}", "embodiment": "g1",
                                           "image": str(photo)}) + "\n" for w in ("forward", "ahead")),
    }
    for name, text in texts.items():
        files[name] = root / name
        files[name].write_text(text)
    return files
