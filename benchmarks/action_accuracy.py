"""How well a FlowDiT checkpoint reads the commands out of a reference video, without a simulator.

    python benchmarks/action_accuracy.py --policy CKPT --dataset data/g1_sim [--split val] [--episodes 20]
                                         [--noise-scales 1,0] [--closed-loop] [--precisions float32,dit-int8]

On every frame of the dataset's held-out episodes (clean expert rehearsals), the first action the policy
samples from its reference window is compared with the expert's command: correlation, regression slope
(below 1: the policy under-reacts, e.g. turns less than the reference shows) and mean absolute error
per channel, in command units. This is the open-loop inverse-dynamics skill that execution accumulates
over an episode; it takes a minute where a lerobot-eval run takes ten.

`--precisions` repeats it with the DiT (`dit-bfloat16`, `dit-int8`: `--policy.inference_dtype`) or the
vision encoder (`encoder-int8`: `--policy.encoder_dtype`) in a lower precision, with the same noise, and
adds each one's mean and max absolute difference from the float32 actions (command units).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_pre_post_processors

from actionnav import schema
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy


def action_accuracy(policy: FlowDiTPolicy, pre, post, dataset: LeRobotDataset, batch_size: int = 32,
                    seed: int = 0) -> tuple[dict[str, dict[str, float]], np.ndarray]:
    """{channel: {corr, slope, mae}} of the sampled first action against the dataset's action; the actions."""
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False)
    predicted, expert = [], []
    torch.manual_seed(seed)
    for batch in loader:
        with torch.no_grad():
            chunk = policy.model.sample(policy.model.condition_from_window(pre(batch)))
        predicted.append(post(chunk[:, 0]).numpy())
        expert.append(batch[schema.ACTION][:, 0].numpy())
    p = np.concatenate(predicted)
    return channel_stats(np.concatenate(expert), p), p


def channel_stats(e: np.ndarray, p: np.ndarray) -> dict[str, dict[str, float]]:
    """{channel: {corr, slope, mae}} of predicted actions `p` against the expert's `e`, both (N, 3)."""
    out = {}
    for i, name in enumerate(schema.ACTION_NAMES):
        x, y = e[:, i], p[:, i]
        slope = float(np.polyfit(x, y, 1)[0]) if x.std() > 1e-6 else float("nan")
        corr = float(np.corrcoef(x, y)[0, 1]) if x.std() > 1e-6 and y.std() > 1e-6 else float("nan")
        out[name] = {"corr": corr, "slope": slope, "mae": float(np.abs(y - x).mean())}
    return out


def set_precision(policy: FlowDiTPolicy, precision: str) -> None:
    """`float32`, `dit-<dtype>` or `encoder-int8` on a loaded policy (its low-precision copies are remade)."""
    valid = ("float32", "dit-bfloat16", "dit-int8", "encoder-int8")
    if precision not in valid:
        raise SystemExit(f"--precisions: unknown {precision!r}; choose from {', '.join(valid)}")
    part, _, dtype = precision.partition("-")
    policy.config.inference_dtype = dtype if part == "dit" else "float32"
    policy.model.encoders.vision_dtype = dtype if part == "encoder" else "float32"
    policy.model._drop_sampling_copies()
    policy.model.encoders._int8 = None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", type=Path, required=True, help="a FlowDiT pretrained_model folder")
    ap.add_argument("--dataset", type=Path, required=True, help="a dataset with a side-car split (build_sim)")
    ap.add_argument("--split", default="val")
    ap.add_argument("--episodes", type=int, default=20, help="how many of the split's episodes")
    ap.add_argument("--noise-scales", default="1,0", help="inference_noise_scale values to compare")
    ap.add_argument("--closed-loop", action="store_true", help="condition on the live camera as in closed loop")
    ap.add_argument("--precisions", default="float32",
                    help="comma list of float32, dit-bfloat16, dit-int8, encoder-int8 (float32 is always run first)")
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    policy = FlowDiTPolicy.from_pretrained(a.policy)
    cfg = policy.config
    cfg.use_feature_cache = cfg.use_frame_cache = False  # the windows come from the dataset itself here
    cfg.closed_loop = a.closed_loop
    policy.eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(a.policy))
    sidecar = json.loads((a.dataset / schema.SIDECAR_FILE).read_text())
    repo_id = f"local/{a.dataset.name}"
    meta = LeRobotDatasetMetadata(repo_id, root=a.dataset)  # the metadata only, not the whole dataset
    episodes = sidecar["splits"].get(a.split, [])[: a.episodes]
    if not episodes:
        raise SystemExit(f"{a.dataset} holds no {a.split} episodes: build them with `python -m actionnav.datasets.build_sim "
                         f"--splits {a.split} --out DIR ...` (the recipe of the training data) and pass --dataset DIR")
    dataset = LeRobotDataset(repo_id, root=a.dataset, episodes=episodes,
                             delta_timestamps=resolve_delta_timestamps(cfg, meta))
    print(f"{a.policy}\n{len(episodes)} {a.split} episodes of {a.dataset} ({dataset.num_frames} frames), "
          f"{'closed' if a.closed_loop else 'open'} loop\n")
    precisions = ["float32", *(p for p in a.precisions.split(",") if p and p != "float32")]
    print("| precision | noise scale | " + " | ".join(f"{n} corr | {n} slope | {n} MAE" for n in schema.ACTION_NAMES)
          + " | vs float32: mean / max abs |")
    print("|---|---|" + "---:|" * (3 * len(schema.ACTION_NAMES) + 1))
    fp32: dict[float, np.ndarray] = {}
    for precision in precisions:
        set_precision(policy, precision)
        for scale in (float(s) for s in a.noise_scales.split(",") if s):
            cfg.inference_noise_scale = scale
            res, actions = action_accuracy(policy, pre, post, dataset)
            diff = np.abs(actions - fp32.setdefault(scale, actions))
            cells = [f"{res[n][k]:.3f}" for n in schema.ACTION_NAMES for k in ("corr", "slope", "mae")]
            print(f"| {precision} | {scale:g} | " + " | ".join(cells) + f" | {diff.mean():.4f} / {diff.max():.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
