"""FlowDiT control-step benchmark: prints markdown tables for whatever machine runs it.

    python benchmarks/bench_flowdit.py [--device cpu|cuda] [--steps 30] [--frames 121] [--no-compile]

Paper-size DiT (8 blocks, 512 hidden, 10 DDIM steps) with DINOv2-base / CLIP-B-sized frozen encoders
(random weights of the real architectures unless --vision-backbone/--text-encoder name real checkpoints:
the compute is the same). One run measures:
  * the open-loop `select_action` step with the reference features cached: fp32, bf16-stored and int8
    DiT, `torch.compile`d sampler, the distilled 1-step sampler (lerobot_flowdit/distill.py) alone and
    with the int8 DiT; the same step re-encoding the reference every step (no cache);
  * the closed-loop step (cached reference + DINOv2 on the live frame) with the vision encoder in fp32,
    bf16 (where the hardware has bf16, or with --all-precisions) and int8, and the fastest combination;
  * LeRobot's `diffusion` policy as the study trains it (report.train_baseline), timed the same way;
  * a T-frame reference video to T commands (batched `open_loop_commands`, encoding included);
  * a profile of the parts (DINOv2 per frame, one DiT denoising step) and the error of every lower
    precision against fp32 on the condition vector and on the actions, for identical noise.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode
from lerobot.configs import FeatureType, PolicyFeature
from transformers import CLIPTextConfig, CLIPTextModelWithProjection, Dinov2Config, Dinov2Model

from actionnav import schema
from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.hardware import cpu_name, native_bf16
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.tiny_backbones import make_tokenizer

SMALL_IMAGE = 112  # the encoder resolution of the "trained so" rows: 64 patches instead of 256
ONE_STEP = {"num_inference_steps": 1, "prediction_type": "sample", "timestep_spacing": "trailing"}


def _base_sized_backbones(root: Path) -> tuple[str, str]:
    """DINOv2-base and CLIP ViT-B/32 text architectures with random weights (no download needed)."""
    Dinov2Model(Dinov2Config()).save_pretrained(root / "dinov2-base-arch")
    CLIPTextModelWithProjection(CLIPTextConfig(projection_dim=512)).save_pretrained(root / "clip-text-arch")
    make_tokenizer().save_pretrained(root / "clip-text-arch")  # a small vocabulary; the model cost is the same
    return str(root / "dinov2-base-arch"), str(root / "clip-text-arch")


def _image_features() -> dict[str, PolicyFeature]:
    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 224, 224))
    return {schema.LIVE_IMAGE: image, schema.REFERENCE_IMAGE: image}


def _action_features() -> dict[str, PolicyFeature]:
    return {schema.ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,))}


class Policies:
    """FlowDiT policies that share one set of (perturbed random) weights, built on first use."""

    def __init__(self, vision: str, text: str, device: str) -> None:
        self.vision, self.text, self.device = vision, text, device
        self._weights: dict[str, torch.Tensor] | None = None
        self._made: dict[tuple, FlowDiTPolicy] = {}

    def __call__(self, **overrides) -> FlowDiTPolicy:
        key = tuple(sorted(overrides.items()))
        if key not in self._made:
            cfg = FlowDiTConfig(vision_backbone=self.vision, text_encoder=self.text, device=self.device,
                                input_features=_image_features(), output_features=_action_features(), **overrides)
            torch.manual_seed(0)
            policy = FlowDiTPolicy(cfg).to(self.device).eval()
            if self._weights is None:
                with torch.no_grad():  # leave the zero init so the sampler does real work
                    for p in policy.parameters():
                        p.add_(0.02 * torch.randn_like(p))
                self._weights = policy.state_dict()
            policy.load_state_dict(self._weights)
            self._made[key] = policy
        return self._made[key]


def _observation(frames: int, device: str) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        schema.REFERENCE_VIDEO: (torch.rand(1, frames, 224, 224, 3, generator=g) * 255).to(device),
        schema.REFERENCE_LENGTH: torch.tensor([[float(frames)]], device=device),
        schema.LIVE_IMAGE: torch.randn(1, 3, 224, 224, generator=g).to(device),
        schema.REFERENCE_IMAGE: torch.randn(1, 3, 224, 224, generator=g).to(device),
        schema.STATE: torch.zeros(1, len(schema.STATE_NAMES), device=device),
        "observation.language.tokens": torch.randint(0, 49000, (1, 77), generator=g).to(device),
        "observation.language.attention_mask": torch.ones(1, 77, dtype=torch.long, device=device),
    }


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _mean_ms(fn: Callable[[], object], steps: int, device: str, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    _sync(device)
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    _sync(device)
    return (time.perf_counter() - start) / steps * 1e3


def _time_steps(policy, obs: dict, steps: int, device: str, warmup: int = 2) -> float:
    """Mean ms of `select_action` after the episode's first (encoding) step."""
    policy.reset()
    return _mean_ms(lambda: policy.select_action(dict(obs)), steps, device, warmup)


def _diffusion_peer(device: str):
    """LeRobot's `diffusion` as `report.train_baseline` trains it: 96x96 ResNet-18, 10 DDIM steps, 1 action/plan."""
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    state = {schema.STATE: PolicyFeature(type=FeatureType.STATE, shape=(len(schema.STATE_NAMES),))}
    cfg = DiffusionConfig(input_features={**_image_features(), **state}, output_features=_action_features(),
                          device=device, n_obs_steps=1, horizon=8, n_action_steps=1, num_inference_steps=10,
                          noise_scheduler_type="DDIM", pretrained_backbone_weights=None, use_group_norm=True,
                          resize_shape=(96, 96), down_dims=(64, 128, 256), drop_n_last_frames=0)
    return DiffusionPolicy(cfg).to(device).eval()


def _actions(policy: FlowDiTPolicy, obs: dict, device: str, n: int = 5) -> torch.Tensor:
    policy.reset()
    torch.manual_seed(1)
    return torch.stack([policy.select_action(dict(obs), noise=torch.randn(1, 8, 3, device=device)) for _ in range(n)])


def _condition(policy: FlowDiTPolicy, obs: dict) -> torch.Tensor:
    policy.reset()
    with torch.no_grad():
        return policy._condition(dict(obs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--steps", type=int, default=30, help="timed control steps per row")
    parser.add_argument("--frames", type=int, default=121, help="reference video length")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--vision-backbone", default=None)
    parser.add_argument("--text-encoder", default=None)
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile row")
    parser.add_argument("--all-precisions", action="store_true",
                        help="time the bf16 vision encoder even where bf16 is emulated (AVX2-only CPUs: minutes)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dev, steps = args.device, args.steps
    cpu = dev == "cpu"
    rows: list[tuple[str, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        vision, text = _base_sized_backbones(Path(tmp))
        make = Policies(args.vision_backbone or vision, args.text_encoder or text, dev)
        obs = _observation(args.frames, dev)

        rows.append(("open loop, fp32", _time_steps(make(), obs, steps, dev)))
        rows.append(("open loop, DiT stored in bf16", _time_steps(make(inference_dtype="bfloat16"), obs, steps, dev)))
        if cpu:
            rows.append(("open loop, DiT int8 (dynamic quantization)",
                         _time_steps(make(inference_dtype="int8"), obs, steps, dev)))
        if not args.no_compile:
            start = time.perf_counter()
            compiled = make(compile_sampler=True)
            compiled.reset()
            compiled.select_action(dict(obs))
            compile_s = time.perf_counter() - start
            rows.append((f"open loop, fp32, torch.compile sampler (first step {compile_s:.0f} s)",
                         _time_steps(compiled, obs, steps, dev)))
        rows.append(("open loop, distilled 1-step sampler, fp32", _time_steps(make(**ONE_STEP), obs, steps, dev)))
        if cpu:
            rows.append(("open loop, distilled 1-step sampler, DiT int8",
                         _time_steps(make(**ONE_STEP, inference_dtype="int8"), obs, steps, dev)))
        rows.append(("open loop, no cache (re-encode the reference every step)",
                     _time_steps(make(cache_reference_features=False), obs, max(2, steps // 10), dev, warmup=1)))
        closed_kinds = [("float32", {})]
        if native_bf16(dev) or args.all_precisions:  # emulated bf16 DINOv2 took 2.4 s a frame on an AVX2 EPYC
            closed_kinds.append(("bfloat16", {"encoder_dtype": "bfloat16"}))
        if cpu:
            closed_kinds.append(("int8", {"encoder_dtype": "int8"}))
        for label, extra in closed_kinds:
            rows.append((f"closed loop, vision encoder {label}",
                         _time_steps(make(closed_loop=True, **extra), obs, steps, dev)))
        fastest = {"closed_loop": True, **ONE_STEP, **({"encoder_dtype": "int8", "inference_dtype": "int8"} if cpu
                                                        else {"encoder_dtype": "bfloat16", "inference_dtype": "bfloat16"})}
        rows.append((f"closed loop, 1-step sampler, DiT and vision encoder {fastest['encoder_dtype']}",
                     _time_steps(make(**fastest), obs, steps, dev)))
        small = {"image_size": SMALL_IMAGE}  # a policy trained so (feature cache at that size), not the paper's
        rows.append((f"closed loop, 1-step sampler, fp32, DINOv2 at {SMALL_IMAGE} px (trained so)",
                     _time_steps(make(closed_loop=True, **ONE_STEP, **small), obs, steps, dev)))
        peer = _diffusion_peer(dev)
        rows.append(("LeRobot `diffusion` (the study's baseline: ResNet-18 96x96, 10 DDIM steps)",
                     _mean_ms(lambda: (peer.reset(), peer.select_action(dict(obs))), steps, dev)))

        # Profile: the frozen vision encoder per frame, one DiT denoising step.
        live = obs[schema.LIVE_IMAGE]
        batch = live.expand(16, -1, -1, -1).contiguous()
        profile = []
        flops: list[tuple[int, float, float]] = []
        for label, extra in closed_kinds:
            enc = make(closed_loop=True, **extra).model.encoders
            profile.append((f"DINOv2 {label}, 1 frame", _mean_ms(lambda enc=enc: enc.encode_images(live), 5, dev)))
            profile.append((f"DINOv2 {label}, per frame in a batch of 16",
                            _mean_ms(lambda enc=enc: enc.encode_images(batch), 2, dev, warmup=1) / 16))
        for size in (224, SMALL_IMAGE):
            enc = make(**({} if size == 224 else small)).model.encoders
            frame = torch.randn(1, 3, size, size, device=dev)
            with FlopCounterMode(display=False) as counter:
                enc.vision(pixel_values=frame)
            ms = _mean_ms(lambda enc=enc, frame=frame: enc.vision(pixel_values=frame), 5, dev)
            flops.append((size, counter.get_total_flops() / 1e9, ms))
        ten_step, one_step = make().model, make(**ONE_STEP).model
        cond = _condition(make(), obs)
        noise = torch.randn(1, 8, 3, device=dev)
        profile.append(("DiT fp32, the 10-step DDIM sampler", _mean_ms(lambda: ten_step.sample(cond, noise), 10, dev)))
        profile.append(("DiT fp32, the 1-step sampler", _mean_ms(lambda: one_step.sample(cond, noise), 10, dev)))

        # Error of every lower precision against fp32 (identical noise and inputs).
        reference = {"open": _actions(make(), obs, dev), "closed": _actions(make(closed_loop=True), obs, dev)}
        cond32 = _condition(make(closed_loop=True), obs)
        errors = []
        for label, mode, extra in [("DiT bf16", "open", {"inference_dtype": "bfloat16"}),
                                   *([("DiT int8", "open", {"inference_dtype": "int8"})] if cpu else []),
                                   *[(f"vision encoder {k}", "closed", e) for k, e in closed_kinds[1:]]]:
            policy = make(closed_loop=mode == "closed", **extra)
            action_err = (_actions(policy, obs, dev) - reference[mode]).abs().max().item()
            cond_err = None  # the DiT's precision leaves the condition as it is
            if mode == "closed":
                cond_err = ((_condition(policy, obs) - cond32).norm() / cond32.norm()).item()
            errors.append((label, mode, cond_err, action_err))

        # T-frame video -> T commands, encoding included.
        video = []
        for label, extra in [("fp32", {}), ("1-step sampler", ONE_STEP),
                             ("1-step sampler, vision encoder " + ("int8" if cpu else "bf16"),
                              {**ONE_STEP, "encoder_dtype": "int8" if cpu else "bfloat16"}),
                             (f"1-step sampler, DINOv2 at {SMALL_IMAGE} px (trained so)", {**ONE_STEP, **small})]:
            policy = make(**extra)
            policy.model.encoders.encode_images(obs[schema.LIVE_IMAGE])  # a lazy int8 copy is made outside the clock
            _sync(dev)
            start = time.perf_counter()
            commands = policy.open_loop_commands(obs)
            _sync(dev)
            video.append((label, time.perf_counter() - start))
            assert commands.shape == (1, args.frames, 3) and torch.isfinite(commands).all()

    name = torch.cuda.get_device_name() if dev.startswith("cuda") else cpu_name()
    print(f"device: {dev} ({name}), torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"reference {args.frames} frames, paper-size DiT, 10 DDIM steps unless a row says otherwise"
          + ("" if len(closed_kinds) > 1 else "; no bf16 vision encoder rows: bf16 is emulated here "
             "(--all-precisions times them)") + "\n")
    print("| control step | ms | Hz |\n|---|---:|---:|")
    for label, ms in rows:
        print(f"| {label} | {ms:.1f} | {1000 / ms:.1f} |")
    print("\n| profile | ms |\n|---|---:|")
    for label, ms in profile:
        print(f"| {label} | {ms:.1f} |")
    print("\n| DINOv2 forward, one frame | GFLOP | ms | GFLOP/s |\n|---|---:|---:|---:|")
    for size, gflop, ms in flops:
        print(f"| fp32, {size} px | {gflop:.1f} | {ms:.1f} | {gflop / ms * 1e3:.0f} |")
    print("\n| against fp32 (random weights) | loop | condition: relative L2 error | actions: max abs error "
          "(normalised, 5 steps) |\n|---|---|---:|---:|")
    for label, mode, cond_err, action_err in errors:
        print(f"| {label} | {mode} | {'-' if cond_err is None else f'{cond_err:.2e}'} | {action_err:.2e} |")
    print(f"\n| {args.frames}-frame video -> {args.frames} commands (batched open_loop_commands) | s |\n|---|---:|")
    for label, seconds in video:
        print(f"| {label} | {seconds:.2f} |")


if __name__ == "__main__":
    main()
