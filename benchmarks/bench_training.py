"""Training throughput of FlowDiT, every data path and precision measured in one run.

    python benchmarks/bench_training.py [--steps 10] [--batch-size 8] [--dataset ROOT --repo-id ID]
                                        [--configs demo,paper] [--workers 0,1] [--loss-steps 60]

Two configurations: `demo` (what `action-agent demo` trains: small preset, 64 px flow frames, tiny random
encoders) and `paper` (paper preset, 112 px flow frames, DINOv2-base and CLIP-B-sized encoders with random
weights unless --vision-backbone/--text-encoder name real checkpoints: the cost is the same). Both train
closed loop. Rows, cumulative:

  encoders every step      the window decoded from video, frozen encoders run on it
  feature cache            frozen features read from `feature_cache/` (the window is still decoded)
  + frame cache            the flow CNN's pixels read from `frame_cache/`: no window is decoded
  + bf16 autocast          forward and backward under CPU/GPU autocast (`--policy.use_amp=true`); on a
                           CPU without AMX / AVX-512 BF16 this is emulated and slower than fp32
  + N DataLoader workers   loading overlapped with compute (in bf16 only where the CPU has it)

Each row is LeRobot's real data path: LeRobotDataset with the policy's delta timestamps, a DataLoader,
the uint8 -> float step lerobot-train applies, FlowDiT's preprocessor, forward, backward and an AdamW
step. With --loss-steps, the same steps are trained from one initialisation in fp32 and under bf16
autocast on identical batches and the mean losses are compared.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

import torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.utils.feature_utils import dataset_to_policy_features

from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.feature_cache import build_cache
from lerobot_flowdit.frame_cache import build_frame_cache
from lerobot_flowdit.hardware import cpu_name, native_bf16
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.processor_flowdit import make_flowdit_pre_post_processors


@dataclass(frozen=True)
class Row:
    label: str
    feature_cache: bool = False
    frame_cache: bool = False
    bf16: bool = False
    workers: int = 0


def _autocast(on: bool, device: str):
    return torch.autocast(device_type=device, dtype=torch.bfloat16) if on else contextlib.nullcontext()


class _Trainer:
    """One policy + optimiser + loader for a row, stepping exactly like lerobot-train."""

    def __init__(self, cfg: FlowDiTConfig, repo_id: str, root: Path, batch_size: int, workers: int, seed: int = 0):
        meta = LeRobotDataset(repo_id, root=root).meta
        dataset = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta),
                                 return_uint8=True)
        self.cameras = meta.camera_keys
        torch.manual_seed(seed)
        self.policy = FlowDiTPolicy(cfg, dataset_meta=meta).train()
        self.pre, _ = make_flowdit_pre_post_processors(cfg, dataset_stats=meta.stats)
        self.opt = cfg.get_optimizer_preset().build(self.policy.get_optim_params())
        self.loader = torch.utils.data.DataLoader(
            dataset, batch_size=batch_size, shuffle=True, num_workers=workers, drop_last=True,
            generator=torch.Generator().manual_seed(seed), persistent_workers=workers > 0,
        )
        self.batches = iter(self.loader)

    def next_batch(self) -> dict:
        try:
            batch = next(self.batches)
        except StopIteration:
            self.batches = iter(self.loader)
            batch = next(self.batches)
        for cam in self.cameras:  # what lerobot-train does with uint8 frames before the preprocessor
            if cam in batch and batch[cam].dtype == torch.uint8:
                batch[cam] = batch[cam].float() / 255.0
        return batch

    def step(self, batch: dict, bf16: bool) -> float:
        with _autocast(bf16, "cpu"):
            loss, _ = self.policy.forward(self.pre(batch))
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return loss.item()


def samples_per_second(cfg: FlowDiTConfig, row: Row, repo_id: str, root: Path, steps: int, batch_size: int) -> float:
    trainer = _Trainer(cfg, repo_id, root, batch_size, row.workers)
    for step in range(steps + 2):
        if step == 2:  # the first steps pay one-time costs (threads, allocator, worker start); time the rest
            start = time.perf_counter()
        trainer.step(trainer.next_batch(), row.bf16)
    return steps * batch_size / (time.perf_counter() - start)


def loss_match(cfg: FlowDiTConfig, repo_id: str, root: Path, steps: int, batch_size: int) -> tuple[float, float]:
    """Mean training loss over `steps` identical batches from one initialisation: fp32 and bf16 autocast."""
    fp32 = _Trainer(cfg, repo_id, root, batch_size, 0)
    bf16 = _Trainer(cfg, repo_id, root, batch_size, 0)
    bf16.policy.load_state_dict(fp32.policy.state_dict())
    losses: dict[bool, list[float]] = {False: [], True: []}
    for step in range(steps):
        batch = fp32.next_batch()
        for on, trainer in ((False, fp32), (True, bf16)):
            torch.manual_seed(step)  # the same noise draws and modality dropout in both
            losses[on].append(trainer.step(dict(batch), on))
    tail = max(1, steps // 2)
    return sum(losses[False][-tail:]) / tail, sum(losses[True][-tail:]) / tail


def _configs(names: list[str], tmp: Path, args, features: dict) -> dict[str, FlowDiTConfig]:
    from benchmarks.bench_flowdit import _base_sized_backbones
    from lerobot_flowdit.tiny_backbones import save_tiny_backbones

    io = dict(device="cpu", closed_loop=True, input_features={k: v for k, v in features.items() if k != "action"},
              output_features={"action": features["action"]})
    out = {}
    if "demo" in names:  # the demo's training command (lerobot_policy_flowdit/demo.py)
        vision, text = save_tiny_backbones(tmp / "tiny")
        out["demo"] = dict(vision_backbone=str(vision), text_encoder=str(text), model_preset="small",
                           flow_image_size=64, progress_features="thumbnail", **io)
    if "paper" in names:
        vision, text = _base_sized_backbones(tmp)
        out["paper"] = dict(vision_backbone=args.vision_backbone or vision, text_encoder=args.text_encoder or text,
                            model_preset="paper", flow_image_size=112, **io)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=10, help="timed steps per row")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--configs", default="demo,paper")
    parser.add_argument("--workers", default="1", help="comma-separated DataLoader worker counts for the last rows")
    parser.add_argument("--loss-steps", type=int, default=0, help="fp32-vs-bf16 loss comparison steps (0: skip)")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--dataset", type=Path, default=None, help="a dataset in the navigation schema")
    parser.add_argument("--repo-id", default=None)
    parser.add_argument("--vision-backbone", default=None)
    parser.add_argument("--text-encoder", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bf16 = native_bf16("cpu")  # the worker rows build on bf16 only where the CPU has bf16 instructions
    rows = [Row("encoders every step"), Row("feature cache", feature_cache=True),
            Row("+ frame cache", True, True), Row("+ bf16 autocast", True, True, True)]
    rows += [Row(f"+ frame cache{' + bf16' * bf16} + {n} DataLoader worker{'s' * (n > 1)}", True, True, bf16, n)
             for n in (int(w) for w in args.workers.split(",") if w.strip()) if n > 0]

    results: dict[str, list[tuple[str, float]]] = {}
    losses: dict[str, tuple[float, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.dataset is None:
            from tests.helpers import write_toy_dataset

            root, repo_id = tmp / "toy_nav", "local/toy_nav"
            write_toy_dataset(root, episodes=4, frames=40)
        else:
            root, repo_id = args.dataset, args.repo_id or f"local/{args.dataset.name}"
        features = dataset_to_policy_features(LeRobotDataset(repo_id, root=root).meta.features)
        for name, common in _configs(args.configs.split(","), tmp, args, features).items():
            build_cache(root, repo_id, common["vision_backbone"], common["text_encoder"])  # one-time costs,
            build_frame_cache(root, repo_id, common["flow_image_size"])  # not timed
            results[name] = []
            for row in rows:
                cfg = FlowDiTConfig(use_feature_cache=row.feature_cache, use_frame_cache=row.frame_cache, **common)
                sps = samples_per_second(cfg, row, repo_id, root, args.steps, args.batch_size)
                results[name].append((row.label, sps))
                print(f"{name}: {row.label}: {sps:.1f} samples/s", file=sys.stderr)
            if args.loss_steps:
                cfg = FlowDiTConfig(use_feature_cache=True, use_frame_cache=True, **common)
                losses[name] = loss_match(cfg, repo_id, root, args.loss_steps, args.batch_size)
        frames = LeRobotDataset(repo_id, root=root).meta.total_frames

    print(f"machine: {cpu_name()} ({'with' if bf16 else 'without'} bf16 instructions), "
          f"{torch.get_num_threads()} threads, torch {torch.__version__}; batch {args.batch_size}, {args.steps} timed steps per row, closed loop, "
          f"dataset of {frames} frames\n")
    names = list(results)
    print("| training | " + " | ".join(f"{n} samples/s | {n} speed-up" for n in names) + " |")
    print("|---|" + "---:|---:|" * len(names))
    for i, (label, _) in enumerate(results[names[0]]):
        cells = []
        for n in names:
            sps, base = results[n][i][1], results[n][1][1]  # speed-up against today's path (feature cache)
            cells += [f"{sps:.1f}", f"{sps / base:.2f}x"]
        print(f"| {label} | " + " | ".join(cells) + " |")
    for n, (a, b) in losses.items():
        print(f"\n{n}: mean loss over the last {max(1, args.loss_steps // 2)} of {args.loss_steps} identical steps: "
              f"fp32 {a:.4f}, bf16 autocast {b:.4f} ({100 * (b - a) / a:+.1f}%)")


if __name__ == "__main__":
    main()
