"""Training throughput with and without the frozen-feature cache, measured in one run.

    python benchmarks/bench_training.py [--steps 10] [--batch-size 8] [--dataset ROOT --repo-id ID]

Uses DINOv2-base and CLIP-B-sized frozen encoders (random weights of the real architectures unless
--vision-backbone/--text-encoder name real checkpoints; the cost is the same) and the paper-size DiT.
Each row is LeRobot's real data path: LeRobotDataset with the policy's delta timestamps, a DataLoader,
FlowDiT's preprocessor, forward, backward and an AdamW step. Prints samples/s and the speed-up.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

import torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.utils.feature_utils import dataset_to_policy_features

from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.feature_cache import build_cache
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.processor_flowdit import make_flowdit_pre_post_processors


def _samples_per_second(cfg: FlowDiTConfig, repo_id: str, root: Path, steps: int, batch_size: int,
                        workers: int) -> float:
    meta = LeRobotDataset(repo_id, root=root).meta
    dataset = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    torch.manual_seed(0)
    policy = FlowDiTPolicy(cfg, dataset_meta=meta).train()
    pre, _ = make_flowdit_pre_post_processors(cfg, dataset_stats=meta.stats)
    opt = cfg.get_optimizer_preset().build(policy.get_optim_params())
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=True, num_workers=workers,
                                         drop_last=True, generator=torch.Generator().manual_seed(0))
    batches = iter(loader)
    timed = 0
    for step in range(steps + 1):
        if step == 1:  # the first step pays one-time costs (threads, allocator); time the rest
            start = time.perf_counter()
        try:
            batch = next(batches)
        except StopIteration:
            batches = iter(loader)
            batch = next(batches)
        loss, _ = policy.forward(pre(batch))
        opt.zero_grad()
        loss.backward()
        opt.step()
        timed += batch_size if step else 0
    return timed / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--workers", type=int, default=0)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--dataset", type=Path, default=None, help="a dataset in the navigation schema")
    parser.add_argument("--repo-id", default=None)
    parser.add_argument("--vision-backbone", default=None)
    parser.add_argument("--text-encoder", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        from benchmarks.bench_flowdit import _base_sized_backbones

        vision, text = _base_sized_backbones(tmp)
        vision, text = args.vision_backbone or vision, args.text_encoder or text
        if args.dataset is None:
            from tests.helpers import write_toy_dataset

            root, repo_id = tmp / "toy_nav", "local/toy_nav"
            write_toy_dataset(root, episodes=4, frames=40)
        else:
            root, repo_id = args.dataset, args.repo_id or f"local/{args.dataset.name}"
        features = dataset_to_policy_features(LeRobotDataset(repo_id, root=root).meta.features)
        common = dict(
            vision_backbone=vision, text_encoder=text, device="cpu",
            input_features={k: v for k, v in features.items() if k != "action"},
            output_features={"action": features["action"]},
        )
        start = time.perf_counter()
        build_cache(root, repo_id, vision, text)
        build_s = time.perf_counter() - start
        rows = [
            ("encoders every step", _samples_per_second(FlowDiTConfig(**common), repo_id, root, args.steps,
                                                        args.batch_size, args.workers)),
            ("feature cache", _samples_per_second(FlowDiTConfig(use_feature_cache=True, **common), repo_id, root,
                                                  args.steps, args.batch_size, args.workers)),
        ]
        frames = LeRobotDataset(repo_id, root=root).meta.total_frames

    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, threads "
          f"{torch.get_num_threads()}, batch {args.batch_size}, {args.steps} timed steps, paper-size DiT, "
          "DINOv2-base + CLIP-B/32 text sized encoders\n")
    print("| training | samples/s |\n|---|---|")
    for label, sps in rows:
        print(f"| {label} | {sps:.2f} |")
    print(f"\nspeed-up with the cache: {rows[1][1] / rows[0][1]:.1f}x "
          f"(one-time cache build: {build_s:.1f} s for {frames} frames)")


if __name__ == "__main__":
    main()
