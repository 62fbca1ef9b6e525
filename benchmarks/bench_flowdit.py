"""FlowDiT control-step benchmark: prints a markdown table for whatever machine runs it.

    python benchmarks/bench_flowdit.py [--device cpu|cuda] [--steps 30] [--frames 121]

Measures, with the paper-size DiT (8 blocks, 512 hidden, 10 DDIM steps) and DINOv2-base / CLIP-B-sized
frozen encoders (random weights of the real architectures unless --vision-backbone/--text-encoder name
real checkpoints: compute cost is the same):
  * open-loop `select_action` step with the reference features cached (fp32 and bf16),
  * the same step re-encoding the reference every step (no cache),
  * the closed-loop step (cached reference + DINOv2 on the live frame),
  * the open-loop step with a distilled 1-step sampler (lerobot_flowdit/distill.py; same DiT, one call),
  * turning a T-frame reference video into T commands: sequentially and batched.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import torch
from lerobot.configs import FeatureType, PolicyFeature
from transformers import CLIPTextConfig, CLIPTextModelWithProjection, Dinov2Config, Dinov2Model

from actionnav import schema
from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.tiny_backbones import make_tokenizer


def _base_sized_backbones(root: Path) -> tuple[str, str]:
    """DINOv2-base and CLIP ViT-B/32 text architectures with random weights (no download needed)."""
    Dinov2Model(Dinov2Config()).save_pretrained(root / "dinov2-base-arch")
    CLIPTextModelWithProjection(CLIPTextConfig(projection_dim=512)).save_pretrained(root / "clip-text-arch")
    make_tokenizer().save_pretrained(root / "clip-text-arch")  # a small vocabulary; the model cost is the same
    return str(root / "dinov2-base-arch"), str(root / "clip-text-arch")


def _policy(vision: str, text: str, device: str, **overrides) -> FlowDiTPolicy:
    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 224, 224))
    cfg = FlowDiTConfig(
        vision_backbone=vision, text_encoder=text, device=device,
        input_features={schema.LIVE_IMAGE: image, schema.REFERENCE_IMAGE: image},
        output_features={schema.ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,))},
        **overrides,
    )
    torch.manual_seed(0)
    policy = FlowDiTPolicy(cfg).to(device).eval()
    with torch.no_grad():  # leave the zero init so the sampler does real work
        for p in policy.parameters():
            p.add_(0.02 * torch.randn_like(p))
    return policy


def _observation(frames: int, device: str) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        schema.REFERENCE_VIDEO: (torch.rand(1, frames, 224, 224, 3, generator=g) * 255).to(device),
        schema.REFERENCE_LENGTH: torch.tensor([[float(frames)]], device=device),
        schema.LIVE_IMAGE: torch.randn(1, 3, 224, 224, generator=g).to(device),
        "observation.language.tokens": torch.randint(0, 49000, (1, 77), generator=g).to(device),
        "observation.language.attention_mask": torch.ones(1, 77, dtype=torch.long, device=device),
    }


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _time_steps(policy: FlowDiTPolicy, obs: dict, steps: int, device: str, warmup: int = 2) -> float:
    """Mean ms of `select_action` after the episode's first (encoding) step."""
    policy.reset()
    for _ in range(warmup):
        policy.select_action(obs)
    _sync(device)
    start = time.perf_counter()
    for _ in range(steps):
        policy.select_action(obs)
    _sync(device)
    return (time.perf_counter() - start) / steps * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--steps", type=int, default=30, help="timed control steps per row")
    parser.add_argument("--frames", type=int, default=121, help="reference video length")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--vision-backbone", default=None)
    parser.add_argument("--text-encoder", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dev = args.device

    with tempfile.TemporaryDirectory() as tmp:
        vision, text = _base_sized_backbones(Path(tmp))
        vision = args.vision_backbone or vision
        text = args.text_encoder or text
        obs = _observation(args.frames, dev)
        fp32 = _policy(vision, text, dev)
        bf16 = _policy(vision, text, dev, inference_dtype="bfloat16")
        bf16.load_state_dict(fp32.state_dict())
        int8 = _policy(vision, text, dev, inference_dtype="int8") if dev == "cpu" else None
        if int8 is not None:
            int8.load_state_dict(fp32.state_dict())
        uncached = _policy(vision, text, dev, cache_reference_features=False)
        uncached.load_state_dict(fp32.state_dict())
        closed = _policy(vision, text, dev, closed_loop=True)
        closed.load_state_dict(fp32.state_dict())
        one_step = _policy(vision, text, dev, num_inference_steps=1, prediction_type="sample", timestep_spacing="trailing")
        one_step.load_state_dict(fp32.state_dict())

        rows = []
        cached_ms = _time_steps(fp32, obs, args.steps, dev)
        rows.append(("open loop, reference cached, fp32", cached_ms))
        bf16_ms = _time_steps(bf16, obs, args.steps, dev)
        rows.append(("open loop, reference cached, bf16 autocast", bf16_ms))
        if int8 is not None:
            rows.append(("open loop, reference cached, int8 dynamic quantization", _time_steps(int8, obs, args.steps, dev)))
        rows.append(("open loop, no cache (re-encode reference every step)",
                     _time_steps(uncached, obs, max(2, args.steps // 10), dev, warmup=1)))
        rows.append(("closed loop (cached reference + live DINOv2)", _time_steps(closed, obs, args.steps, dev)))
        rows.append(("open loop, reference cached, distilled 1-step sampler, fp32", _time_steps(one_step, obs, args.steps, dev)))

        # Lower-precision error against fp32 on identical noise.
        errs = {}
        for label, policy in (("fp32", fp32), ("bf16", bf16), ("int8", int8)):
            if policy is None:
                continue
            policy.reset()
            torch.manual_seed(1)
            errs[label] = torch.stack([policy.select_action(obs, noise=torch.randn(1, 8, 3, device=dev))
                                       for _ in range(5)])
        low_precision = {k: (v - errs["fp32"]).abs().max().item() for k, v in errs.items() if k != "fp32"}

        # T-frame video -> T commands: sequential select_action calls (first call encodes) vs batched.
        fp32.reset()
        _sync(dev)
        start = time.perf_counter()
        for _ in range(args.frames):
            fp32.select_action(obs)
        _sync(dev)
        seq_s = time.perf_counter() - start
        start = time.perf_counter()
        commands = fp32.open_loop_commands(obs)
        _sync(dev)
        batched_s = time.perf_counter() - start
        assert commands.shape == (1, args.frames, 3) and torch.isfinite(commands).all()
        start = time.perf_counter()
        one_step.open_loop_commands(obs)
        _sync(dev)
        one_step_s = time.perf_counter() - start

    name = torch.cuda.get_device_name() if dev.startswith("cuda") else (platform.processor() or platform.machine())
    print(f"device: {dev} ({name}), torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"reference {args.frames} frames, 10 DDIM steps unless a row says otherwise, paper-size DiT\n")
    print("| control step | ms | Hz |\n|---|---|---|")
    for label, ms in rows:
        print(f"| {label} | {ms:.1f} | {1000 / ms:.1f} |")
    for label, err in low_precision.items():
        print(f"\n{label} vs fp32: max |action difference| over 5 steps = {err:.2e} (normalised units)")
    print(f"\n| {args.frames}-frame video -> {args.frames} commands | s |\n|---|---|")
    print(f"| sequential select_action (incl. one-time encoding) | {seq_s:.2f} |")
    print(f"| batched open_loop_commands (incl. encoding) | {batched_s:.2f} |")
    print(f"| batched open_loop_commands, distilled 1-step sampler (incl. encoding) | {one_step_s:.2f} |")


if __name__ == "__main__":
    main()
