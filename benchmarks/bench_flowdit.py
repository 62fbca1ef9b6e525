"""FlowDiT control-step benchmark: markdown tables for whatever machine runs it, each row printed as measured.

    python benchmarks/bench_flowdit.py [--rows NAME,...] [--device cpu|cuda] [--steps 10] [--frames 121]
    python benchmarks/bench_flowdit.py --policy outputs/train/RUN/checkpoints/last/pretrained_model

Without --policy the rows time a paper-size DiT (8 blocks, 512 hidden, 10 DDIM steps; --preset picks another)
with DINOv2-base / CLIP-B-sized frozen encoders (random weights of the real architectures unless
--vision-backbone/--text-encoder name real checkpoints: the compute is the same):
  * the open-loop `select_action` step with the reference features cached: fp32, bf16-stored and int8
    DiT, `torch.compile`d sampler, the distilled 1-step sampler (lerobot_flowdit/distill.py) alone and
    with the int8 DiT; the same step re-encoding the reference every step (no cache);
  * the closed-loop step (cached reference + DINOv2 on the live frame) with the vision encoder in fp32,
    bf16 (where the hardware has bf16, or with --all-precisions) and int8, and the fastest combination;
  * the CPU deploy preset (configs/deploy_cpu.json: DINOv2-small-sized encoder at 112 px on the reference
    only, small DiT, 1-step sampler, int8; bf16 off the CPU) open and closed loop, with DINOv2 back on the
    live frame, its T commands, and a profile of the parts of its step;
  * LeRobot's `diffusion` policy as the study trains it (report.train_baseline), timed the same way;
  * a T-frame reference video to T commands (batched `open_loop_commands`, encoding included);
  * a profile of the parts (DINOv2 per frame, one DiT denoising step), DINOv2's FLOPs, and the error of
    every lower precision against fp32 on the condition vector and on the actions, for identical noise.
A step row is the mean of --steps `select_action` calls after the episode's first (reference-encoding)
step and two warm-up steps; rows with the same encoder settings share that first step's features.

With --policy CKPT (a `pretrained_model` folder saved by lerobot-train, or a Hub id) the default rows
time that checkpoint as it is deployed: its own preset, encoders, image sizes, sampler and precisions,
with its saved pre/post-processors around every call, open loop (cached reference features), closed
loop (the live frame encoded every step) and a --frames-long reference to as many commands.

--rows takes names and groups (comma-separated, repeatable): `default` (what runs without --rows; with
--policy, the checkpoint's rows), `all` (every row this device has) and `policy`. The default set takes a
few minutes on a 2-core CPU; the rows marked opt-in below take much longer there (on a GPU all are fast).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature
from torch.utils.flop_counter import FlopCounterMode
from tqdm import tqdm
from transformers import CLIPTextConfig, CLIPTextModelWithProjection, Dinov2Config, Dinov2Model
from transformers.utils import logging as transformers_logging

from actionnav import schema
from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.hardware import cpu_name, native_bf16
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.tiny_backbones import make_tokenizer

SMALL_IMAGE = 112  # the encoder resolution of the "trained so" rows: 64 patches instead of 256
DEPLOY_RECIPE = Path(__file__).resolve().parents[1] / "configs" / "deploy_cpu.json"
# the deploy recipe's policy fields that change inference (its training flags do not)
DEPLOY_FIELDS = ("image_size", "flow_image_size", "closed_loop", "use_obs_vision", "progress_features", "prediction_type",
                 "num_inference_steps", "timestep_spacing", "inference_dtype", "encoder_dtype")
ONE_STEP = {"num_inference_steps": 1, "prediction_type": "sample", "timestep_spacing": "trailing"}
INSTRUCTION = "walk toward the table"  # what the checkpoint rows' preprocessor tokenises every step


def _base_sized_vision(root: Path) -> str:
    """The DINOv2-base architecture with random weights (no download needed)."""
    Dinov2Model(Dinov2Config()).save_pretrained(root / "dinov2-base-arch")
    return str(root / "dinov2-base-arch")


def _small_sized_vision(root: Path) -> str:
    """The DINOv2-small architecture (the deploy recipe's `facebook/dinov2-small`) with random weights."""
    Dinov2Model(Dinov2Config(hidden_size=384, num_attention_heads=6)).save_pretrained(root / "dinov2-small-arch")
    return str(root / "dinov2-small-arch")


def deploy_settings(device: str) -> tuple[str, dict]:
    """(DiT preset, inference overrides) of configs/deploy_cpu.json; off the CPU its int8 becomes bf16."""
    policy = json.loads(DEPLOY_RECIPE.read_text())["policy"]
    low = {"int8": "int8" if device == "cpu" else "bfloat16"}
    return policy["model_preset"], {k: low.get(policy[k], policy[k]) for k in DEPLOY_FIELDS if k in policy}


def _base_sized_text(root: Path) -> str:
    """The CLIP ViT-B/32 text architecture with random weights and a small vocabulary (the model cost is the same)."""
    CLIPTextModelWithProjection(CLIPTextConfig(projection_dim=512)).save_pretrained(root / "clip-text-arch")
    make_tokenizer().save_pretrained(root / "clip-text-arch")
    return str(root / "clip-text-arch")


def _image_features() -> dict[str, PolicyFeature]:
    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 224, 224))
    return {schema.LIVE_IMAGE: image, schema.REFERENCE_IMAGE: image}


def _action_features() -> dict[str, PolicyFeature]:
    return {schema.ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,))}


def _reference_key(cfg: FlowDiTConfig) -> tuple:
    """What a policy's reference features depend on (policies of one `Policies` share the weights)."""
    return (cfg.vision_backbone, cfg.model_preset, cfg.encoder_dtype, cfg.image_size, cfg.flow_image_size,
            tuple(cfg.reference_offsets), cfg.live_flow)


class Policies:
    """FlowDiT policies that share one set of (perturbed random) weights and their frozen encoders, built on first use."""

    def __init__(self, vision: str, text: str, device: str, preset: str) -> None:
        self.vision, self.text, self.device, self.preset = vision, text, device, preset
        self._weights: dict[str, torch.Tensor] | None = None
        self._made: dict[tuple, FlowDiTPolicy] = {}
        self._encoders: dict[str, object] = {}  # one copy per encoder precision (and its lazy int8 copy)

    def __call__(self, **overrides) -> FlowDiTPolicy:
        key = tuple(sorted(overrides.items()))
        if key not in self._made:
            cfg = FlowDiTConfig(vision_backbone=self.vision, text_encoder=self.text, device=self.device,
                                model_preset=self.preset, input_features=_image_features(),
                                output_features=_action_features(), **overrides)
            torch.manual_seed(0)
            policy = FlowDiTPolicy(cfg).to(self.device).eval()
            if self._weights is None:
                with torch.no_grad():  # leave the zero init so the sampler does real work
                    for p in policy.parameters():
                        p.add_(0.02 * torch.randn_like(p))
                self._weights = policy.state_dict()
            policy.load_state_dict(self._weights)
            # frozen and not in the state dict: the same models, so one copy in memory (not a compute change)
            policy.model.encoders = self._encoders.setdefault(cfg.encoder_dtype, policy.model.encoders)
            self._made[key] = policy
        return self._made[key]


def _observation(frames: int, device: str, vocab: int, size: int = 224) -> dict[str, torch.Tensor]:
    """A preprocessed observation: camera frames at the policy's `size` (its preprocessor resizes them so)."""
    g = torch.Generator().manual_seed(0)
    return {
        schema.REFERENCE_VIDEO: (torch.rand(1, frames, 224, 224, 3, generator=g) * 255).to(device),
        schema.REFERENCE_LENGTH: torch.tensor([[float(frames)]], device=device),
        schema.LIVE_IMAGE: torch.randn(1, 3, size, size, generator=g).to(device),
        schema.REFERENCE_IMAGE: torch.randn(1, 3, size, size, generator=g).to(device),
        schema.STATE: torch.zeros(1, len(schema.STATE_NAMES), device=device),
        "observation.language.tokens": torch.randint(0, min(vocab, 49000), (1, 77), generator=g).to(device),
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


def _seconds(fn: Callable[[], object], device: str) -> tuple[float, object]:
    _sync(device)
    start = time.perf_counter()
    out = fn()
    _sync(device)
    return time.perf_counter() - start, out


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


def load_checkpoint(path: str, closed_loop: bool, device: str):
    """(policy, preprocessor, postprocessor) of a FlowDiT checkpoint as `action-agent run` / lerobot-eval load it,
    on `device`, open or closed loop; everything else (preset, encoders, sizes, sampler, precisions) its own."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_pre_post_processors

    cfg = PreTrainedConfig.from_pretrained(path)
    cfg.device, cfg.closed_loop = device, closed_loop
    policy = FlowDiTPolicy.from_pretrained(path, config=cfg).eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=path,
                                         preprocessor_overrides={"device_processor": {"device": device}})
    return policy, pre, post


def describe_checkpoint(cfg: FlowDiTConfig) -> str:
    return (f"preset {cfg.model_preset}, vision {cfg.vision_backbone} at {cfg.image_size} px "
            f"({cfg.encoder_dtype}), flow CNN at {cfg.flow_image_size} px, text {cfg.text_encoder}, "
            f"DiT {cfg.inference_dtype}, {cfg.num_inference_steps} DDIM step(s)"
            f"{', compiled sampler' if cfg.compile_sampler else ''}, "
            f"trained {'closed' if cfg.closed_loop else 'open'} loop")


class Bench:
    """What the rows measure with: the policies, observations and reference features, each made on first use."""

    def __init__(self, args: argparse.Namespace, tmp: Path) -> None:
        self.args, self.dev, self.steps, self.frames = args, args.device, args.steps, args.frames
        self.cpu = self.dev == "cpu"
        self.low = "int8" if self.cpu else "bfloat16"  # the fastest lower precision of this device
        self._tmp = tmp
        self._memo: dict[object, object] = {}
        self._refs: dict[tuple, object] = {}

    def memo(self, key, make: Callable[[], object]):
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    @property
    def text(self) -> str:
        return self.args.text_encoder or self.memo("text", lambda: _base_sized_text(self._tmp))

    def make(self, **overrides) -> FlowDiTPolicy:
        def policies() -> Policies:
            vision = self.args.vision_backbone or _base_sized_vision(self._tmp)
            return Policies(vision, self.text, self.dev, self.args.preset)

        return self.memo("policies", policies)(**overrides)

    def deploy(self, **overrides) -> FlowDiTPolicy:
        """A policy of the deploy recipe (DINOv2-small-sized random encoder, its preset, sizes and precisions)."""
        preset, settings = deploy_settings(self.dev)
        policies = self.memo("deploy", lambda: Policies(_small_sized_vision(self._tmp), self.text, self.dev, preset))
        return policies(**{**settings, **overrides})

    @property
    def obs(self) -> dict[str, torch.Tensor]:
        return self.obs_for(self.make())

    def obs_for(self, policy: FlowDiTPolicy) -> dict[str, torch.Tensor]:
        size, vocab = policy.config.image_size, policy.model.encoders.text.config.vocab_size
        return self.memo(("obs", size, vocab), lambda: _observation(self.frames, self.dev, vocab, size))

    def start_episode(self, policy: FlowDiTPolicy) -> None:
        """Reset `policy` and give it the episode's reference features (encoded once per encoder setting)."""
        policy.reset()
        if not policy.config.cache_reference_features:
            return  # re-encoded every step anyway
        key = _reference_key(policy.config)
        if key in self._refs:
            policy._reference = self._refs[key]
        else:
            with torch.no_grad():
                policy._condition(dict(self.obs_for(policy)))
            self._refs[key] = policy._reference
            policy.reset()
            policy._reference = self._refs[key]

    def time_steps(self, policy: FlowDiTPolicy, steps: int | None = None, warmup: int = 2) -> float:
        """Mean ms of `select_action` after the episode's first (encoding) step."""
        self.start_episode(policy)
        obs = self.obs_for(policy)
        return _mean_ms(lambda: policy.select_action(dict(obs)), steps or self.steps, self.dev, warmup)

    def actions(self, policy: FlowDiTPolicy, n: int = 5) -> torch.Tensor:
        self.start_episode(policy)
        torch.manual_seed(1)
        obs = self.obs_for(policy)
        return torch.stack([policy.select_action(dict(obs), noise=torch.randn(1, 8, 3, device=self.dev))
                            for _ in range(n)])

    def condition(self, policy: FlowDiTPolicy) -> torch.Tensor:
        self.start_episode(policy)
        with torch.no_grad():
            return policy._condition(dict(self.obs_for(policy)))

    def checkpoint(self, closed_loop: bool):
        def load():
            with contextlib.redirect_stdout(sys.stderr):  # lerobot prints where it loads from: not into the table
                return load_checkpoint(self.args.policy, closed_loop, self.dev)

        return self.memo(("checkpoint", closed_loop), load)

    @property
    def deployed_obs(self) -> dict:
        """An env-style observation (what lerobot-eval hands the preprocessor): uint8-range reference, live frame, task."""
        from lerobot_policy_flowdit.run import reference_observation

        def make() -> dict:
            rng = np.random.default_rng(0)
            frames = rng.integers(0, 256, (self.frames, schema.IMAGE_SIZE, schema.IMAGE_SIZE, 3), dtype=np.uint8)
            return reference_observation(frames, INSTRUCTION)

        return self.memo("deployed_obs", make)


# ---- rows ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Row:
    name: str
    table: str  # a key of TABLES
    help: str
    measure: Callable[[Bench], list[tuple]]  # -> the table's lines, as tuples of its cells
    default: bool = True  # False: opt-in (slow on a CPU)
    needs: str | None = None  # "cpu" (dynamic int8), "bf16" (default only where bf16 is native), "policy"


def _step_row(label: str, steps: Callable[[Bench], int] | None = None, warmup: int = 2, **overrides):
    def measure(b: Bench) -> list[tuple]:
        return [(label, b.time_steps(b.make(**overrides), steps(b) if steps else None, warmup))]
    return measure


def _compile_row(b: Bench) -> list[tuple]:
    start = time.perf_counter()
    compiled = b.make(compile_sampler=True)
    b.start_episode(compiled)
    compiled.select_action(dict(b.obs))
    compile_s = time.perf_counter() - start
    return [(f"open loop, fp32, torch.compile sampler (first step {compile_s:.0f} s)", b.time_steps(compiled))]


def _fastest(b: Bench) -> dict:
    return {"closed_loop": True, **ONE_STEP, "encoder_dtype": b.low, "inference_dtype": b.low}


def _fastest_row(b: Bench) -> list[tuple]:
    return [(f"closed loop, 1-step sampler, DiT and vision encoder {b.low}", b.time_steps(b.make(**_fastest(b))))]


def _diffusion_row(b: Bench) -> list[tuple]:
    peer = _diffusion_peer(b.dev)
    obs = b.obs
    return [("LeRobot `diffusion` (the study's baseline: ResNet-18 96x96, 10 DDIM steps)",
             _mean_ms(lambda: (peer.reset(), peer.select_action(dict(obs))), b.steps, b.dev))]


def _encoder_kinds(b: Bench) -> list[tuple[str, dict]]:
    kinds = [("float32", {})]
    if native_bf16(b.dev) or b.args.all_precisions:  # emulated bf16 DINOv2 took 2.4 s a frame on an AVX2 EPYC
        kinds.append(("bfloat16", {"encoder_dtype": "bfloat16"}))
    if b.cpu:
        kinds.append(("int8", {"encoder_dtype": "int8"}))
    return kinds


def _profile_dinov2(b: Bench) -> list[tuple]:
    live = b.obs[schema.LIVE_IMAGE]
    batch = live.expand(16, -1, -1, -1).contiguous()
    out = []
    for label, extra in _encoder_kinds(b):
        enc = b.make(closed_loop=True, **extra).model.encoders
        out.append((f"DINOv2 {label}, 1 frame", _mean_ms(lambda enc=enc: enc.encode_images(live), 5, b.dev)))
        out.append((f"DINOv2 {label}, per frame in a batch of 16",
                    _mean_ms(lambda enc=enc: enc.encode_images(batch), 2, b.dev, warmup=1) / 16))
    return out


def _profile_dit(b: Bench) -> list[tuple]:
    ten_step, one_step = b.make().model, b.make(**ONE_STEP).model
    cond = b.condition(b.make())
    noise = torch.randn(1, 8, 3, device=b.dev)
    return [("DiT fp32, the 10-step DDIM sampler", _mean_ms(lambda: ten_step.sample(cond, noise), 10, b.dev)),
            ("DiT fp32, the 1-step sampler", _mean_ms(lambda: one_step.sample(cond, noise), 10, b.dev))]


def _profile_deploy(b: Bench) -> list[tuple]:
    """The parts of the deploy preset's closed-loop step and of its T commands, each timed alone."""
    policy = b.deploy(closed_loop=True)
    model, obs = policy.model, b.obs_for(policy)
    b.start_episode(policy)
    ref, frame = policy._reference, model.live_frame(obs)
    live = model.encode_live_features(obs)
    position = torch.zeros_like(ref.length)
    cond = model.condition_at(ref, position, live.vision, live.small)
    batch = frame.expand(model.encoders.batch_size, -1, -1, -1).contiguous()
    rows = [
        ("deploy step: live frame to flow resolution, thumbnail, servo band",
         _mean_ms(lambda: model.encode_live_features(obs), 10, b.dev)),
        ("deploy step: condition (tracker, registration pair through the flow CNN, window lookup)",
         _mean_ms(lambda: model.condition_at(ref, policy._position_for(ref, live), live.vision, live.small), 10, b.dev)),
        (f"deploy step: DiT, {policy.config.num_inference_steps}-step sampler, {policy.config.inference_dtype}",
         _mean_ms(lambda: model.sample(cond), 10, b.dev)),
        (f"deploy: DINOv2-small-sized {policy.config.encoder_dtype} on one frame (what use_obs_vision adds a step)",
         _mean_ms(lambda: model.encoders.encode_images(frame), 5, b.dev)),
        (f"deploy T commands: DINOv2-small-sized {policy.config.encoder_dtype}, per frame in a batch of "
         f"{model.encoders.batch_size}", _mean_ms(lambda: model.encoders.encode_images(batch), 2, b.dev, 1)
         / model.encoders.batch_size),
    ]
    small = model._flow_frames(batch)
    rows.append((f"deploy T commands: flow CNN, per frame pair in a batch of {model.encoders.batch_size}",
                 _mean_ms(lambda: model.flow.pair_features(small, small), 2, b.dev, 1) / model.encoders.batch_size))
    return rows


def _flops_row(b: Bench) -> list[tuple]:
    out = []
    for size in (224, SMALL_IMAGE):
        enc = b.make(**({} if size == 224 else {"image_size": SMALL_IMAGE})).model.encoders
        frame = torch.randn(1, 3, size, size, device=b.dev)
        with torch.no_grad():
            with FlopCounterMode(display=False) as counter:
                enc.vision(pixel_values=frame)
            ms = _mean_ms(lambda enc=enc, frame=frame: enc.vision(pixel_values=frame), 5, b.dev)
        out.append((f"fp32, {size} px", counter.get_total_flops() / 1e9, ms))
    return out


def _error_row(label: str, mode: str, **extra):
    """Error of a lower precision against fp32 (identical noise and inputs)."""
    def measure(b: Bench) -> list[tuple]:
        closed = mode == "closed"
        reference = b.memo(("fp32 actions", mode), lambda: b.actions(b.make(closed_loop=closed)))
        policy = b.make(closed_loop=closed, **extra)
        action_err = (b.actions(policy) - reference).abs().max().item()
        cond_err = None  # the DiT's precision leaves the condition as it is
        if closed:
            cond32 = b.memo("fp32 closed condition", lambda: b.condition(b.make(closed_loop=True)))
            cond_err = ((b.condition(policy) - cond32).norm() / cond32.norm()).item()
        return [(label, mode, cond_err, action_err)]
    return measure


def _commands_row(label: str | Callable[[Bench], str], make: Callable[[Bench], FlowDiTPolicy]):
    """A T-frame reference video to T commands (batched open_loop_commands), encoding included."""
    def measure(b: Bench) -> list[tuple]:
        policy = make(b)
        policy.model.encoders.encode_images(b.obs_for(policy)[schema.LIVE_IMAGE])  # lazy int8 copies are made outside the clock
        policy.model.sample(torch.zeros(1, policy.model.cond_dim, device=b.dev))
        seconds, commands = _seconds(lambda: policy.open_loop_commands(b.obs_for(policy)), b.dev)
        assert commands.shape == (1, b.frames, 3) and torch.isfinite(commands).all()
        return [(label if isinstance(label, str) else label(b), seconds)]
    return measure


def _deploy_label(b: Bench, **overrides) -> str:
    cfg = b.deploy(**overrides).config
    return (f"deploy preset: {cfg.model_preset} DiT, DINOv2-small-sized at {cfg.image_size} px, "
            f"{cfg.num_inference_steps}-step sampler, DiT {cfg.inference_dtype}, encoder {cfg.encoder_dtype}")


def _deploy_step_row(closed_loop: bool, **overrides):
    def measure(b: Bench) -> list[tuple]:
        policy = b.deploy(closed_loop=closed_loop, **overrides)
        if not closed_loop:
            loop = "open loop"
        elif policy.model.live_vision_used:
            loop = "closed loop, DINOv2 on the live frame every step"
        else:
            loop = "closed loop, live frame through the flow CNN and thumbnails"
        return [(f"{_deploy_label(b, **overrides)}, {loop}", b.time_steps(policy))]
    return measure


def _policy_step_row(closed_loop: bool):
    def measure(b: Bench) -> list[tuple]:
        policy, pre, post = b.checkpoint(closed_loop)
        obs = b.deployed_obs

        def step():
            with torch.no_grad():
                return post(policy.select_action(pre(dict(obs))))

        policy.reset()
        step()  # the episode's first step encodes the reference
        ms = _mean_ms(step, b.steps, b.dev)
        what = "closed loop (a live frame every step)" if closed_loop else "open loop (cached reference features)"
        return [(f"checkpoint, {what}, pre/post-processors included", ms)]
    return measure


def _policy_commands_row(b: Bench) -> list[tuple]:
    policy, pre, post = b.checkpoint(False)
    policy.model.encoders.encode_images(torch.zeros(1, 3, policy.config.image_size, policy.config.image_size,
                                                    device=b.dev))  # lazy int8 copies are made outside the clock
    policy.model.sample(torch.zeros(1, policy.model.cond_dim, device=b.dev))
    obs = b.deployed_obs

    def commands():
        with torch.no_grad():  # what `action-agent run` does
            return post(policy.open_loop_commands(pre(dict(obs)))[0])

    seconds, out = _seconds(commands, b.dev)
    assert out.shape == (b.frames, 3) and torch.isfinite(out).all()
    return [(f"checkpoint ({b.frames} commands), pre/post-processors included", seconds)]


SMALL = {"image_size": SMALL_IMAGE}  # a policy trained so (feature cache at that size), not the paper's
ROWS: list[Row] = [
    Row("open-fp32", "step", "open loop, fp32", _step_row("open loop, fp32")),
    Row("open-bf16", "step", "open loop, DiT stored in bf16",
        _step_row("open loop, DiT stored in bf16", inference_dtype="bfloat16"), needs="bf16"),
    Row("open-int8", "step", "open loop, DiT int8", _step_row(
        "open loop, DiT int8 (dynamic quantization)", inference_dtype="int8"), needs="cpu"),
    Row("open-compile", "step", "open loop, torch.compile'd sampler (compiles for minutes on a CPU)",
        _compile_row, default=False),
    Row("open-1step", "step", "open loop, distilled 1-step sampler",
        _step_row("open loop, distilled 1-step sampler, fp32", **ONE_STEP)),
    Row("open-1step-int8", "step", "open loop, 1-step sampler, DiT int8",
        _step_row("open loop, distilled 1-step sampler, DiT int8", **ONE_STEP, inference_dtype="int8"), needs="cpu"),
    Row("open-no-cache", "step", "open loop re-encoding the reference every step (tens of s a step on a CPU)",
        _step_row("open loop, no cache (re-encode the reference every step)", lambda b: max(2, b.steps // 10),
                  warmup=1, cache_reference_features=False), default=False),
    Row("closed-fp32", "step", "closed loop, vision encoder fp32",
        _step_row("closed loop, vision encoder float32", closed_loop=True)),
    Row("closed-bf16", "step", "closed loop, vision encoder bf16",
        _step_row("closed loop, vision encoder bfloat16", closed_loop=True, encoder_dtype="bfloat16"), needs="bf16"),
    Row("closed-int8", "step", "closed loop, vision encoder int8",
        _step_row("closed loop, vision encoder int8", closed_loop=True, encoder_dtype="int8"), needs="cpu"),
    Row("closed-fastest", "step", "closed loop, 1-step sampler, DiT and vision encoder int8 (CPU) / bf16 (GPU)",
        _fastest_row),
    Row("closed-112px", "step", f"closed loop, 1-step sampler, DINOv2 at {SMALL_IMAGE} px",
        _step_row(f"closed loop, 1-step sampler, fp32, DINOv2 at {SMALL_IMAGE} px (trained so)",
                  closed_loop=True, **ONE_STEP, **SMALL)),
    Row("deploy-open", "step", "the deploy preset (configs/deploy_cpu.json), open loop", _deploy_step_row(False)),
    Row("deploy-closed", "step", "the deploy preset (configs/deploy_cpu.json), closed loop", _deploy_step_row(True)),
    Row("deploy-closed-live-dinov2", "step", "the deploy preset with DINOv2 on the live frame (use_obs_vision)",
        _deploy_step_row(True, use_obs_vision=True)),
    Row("diffusion", "step", "LeRobot's diffusion policy as the study trains it", _diffusion_row),
    Row("policy-open", "step", "--policy: open loop, as deployed", _policy_step_row(False), needs="policy"),
    Row("policy-closed", "step", "--policy: closed loop, as deployed", _policy_step_row(True), needs="policy"),
    Row("profile-dinov2", "profile", "DINOv2 per frame, alone and in a batch of 16, per precision",
        _profile_dinov2, default=False),
    Row("profile-dit", "profile", "the DiT's 10-step and 1-step samplers alone", _profile_dit, default=False),
    Row("profile-deploy", "profile", "the parts of the deploy preset's closed-loop step and T commands",
        _profile_deploy),
    Row("flops", "flops", f"DINOv2 GFLOP and GFLOP/s per frame at 224 and {SMALL_IMAGE} px", _flops_row),
    Row("error-dit-bf16", "errors", "bf16 DiT against fp32", _error_row("DiT bf16", "open", inference_dtype="bfloat16")),
    Row("error-dit-int8", "errors", "int8 DiT against fp32", _error_row("DiT int8", "open", inference_dtype="int8"),
        needs="cpu"),
    Row("error-encoder-bf16", "errors", "bf16 vision encoder against fp32",
        _error_row("vision encoder bfloat16", "closed", encoder_dtype="bfloat16"), needs="bf16"),
    Row("error-encoder-int8", "errors", "int8 vision encoder against fp32",
        _error_row("vision encoder int8", "closed", encoder_dtype="int8"), needs="cpu"),
    Row("commands-fp32", "commands", "T commands, fp32 (about a minute on a CPU)",
        _commands_row("fp32", lambda b: b.make()), default=False),
    Row("commands-1step", "commands", "T commands, 1-step sampler",
        _commands_row("1-step sampler", lambda b: b.make(**ONE_STEP)), default=False),
    Row("commands-1step-low", "commands", "T commands, 1-step sampler, vision encoder int8 (CPU) / bf16 (GPU)",
        _commands_row(lambda b: f"1-step sampler, vision encoder {b.low}",
                      lambda b: b.make(**ONE_STEP, encoder_dtype=b.low)), default=False),
    Row("commands-112px", "commands", f"T commands, 1-step sampler, DINOv2 at {SMALL_IMAGE} px",
        _commands_row(f"1-step sampler, DINOv2 at {SMALL_IMAGE} px (trained so)", lambda b: b.make(**ONE_STEP, **SMALL)),
        default=False),
    Row("deploy-commands", "commands", "T commands, the deploy preset (configs/deploy_cpu.json)",
        _commands_row(_deploy_label, lambda b: b.deploy(closed_loop=False))),
    Row("policy-commands", "commands", "--policy: T commands as `action-agent run` makes them",
        _policy_commands_row, needs="policy"),
]
BY_NAME = {row.name: row for row in ROWS}
GROUPS = ("default", "all", "policy")


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


TABLES: dict[str, tuple[Callable[[Bench], str], Callable[..., str]]] = {
    "step": (lambda b: "| control step | ms | Hz |\n|---|---:|---:|",
             lambda label, ms: f"| {label} | {ms:.1f} | {1000 / ms:.1f} |"),
    "profile": (lambda b: "| profile | ms |\n|---|---:|", lambda label, ms: f"| {label} | {ms:.1f} |"),
    "flops": (lambda b: "| DINOv2 forward, one frame | GFLOP | ms | GFLOP/s |\n|---|---:|---:|---:|",
              lambda label, gflop, ms: f"| {label} | {gflop:.1f} | {ms:.1f} | {gflop / ms * 1e3:.0f} |"),
    "errors": (lambda b: "| against fp32 (random weights) | loop | condition: relative L2 error | actions: max abs "
                         "error (normalised, 5 steps) |\n|---|---|---:|---:|",
               lambda label, mode, cond, act: f"| {label} | {mode} | {_fmt(cond, '.2e')} | {_fmt(act, '.2e')} |"),
    "commands": (lambda b: f"| {b.frames}-frame video -> {b.frames} commands (batched open_loop_commands, encoding "
                           "included) | s |\n|---|---:|",
                 lambda label, seconds: f"| {label} | {seconds:.2f} |"),
}


def _unavailable(row: Row, args: argparse.Namespace) -> str | None:
    if row.needs == "cpu" and args.device != "cpu":
        return "CPU only (dynamic int8 quantization)"
    if row.needs == "policy" and not args.policy:
        return "needs --policy CKPT"
    return None


def select_rows(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[Row]:
    """The rows --rows names (groups expanded), in table order; unknown or unavailable names are parser errors."""
    asked = [n.strip() for arg in (args.rows or ["default"]) for n in arg.split(",") if n.strip()]
    unknown = [n for n in asked if n not in BY_NAME and n not in GROUPS]
    if unknown:
        parser.error(f"unknown row(s) {', '.join(unknown)}; valid rows: {', '.join(BY_NAME)} "
                     f"(groups: {', '.join(GROUPS)})")
    bf16 = native_bf16(args.device) or args.all_precisions
    chosen: set[str] = set()
    for name in asked:
        if name == "all":
            chosen |= {r.name for r in ROWS if not _unavailable(r, args) and (r.needs != "bf16" or bf16)}
        elif name == "policy":
            chosen |= {r.name for r in ROWS if r.needs == "policy"}
        elif name == "default":
            chosen |= {r.name for r in ROWS if not _unavailable(r, args) and (
                r.needs == "policy" if args.policy else r.default and (r.needs != "bf16" or bf16))}
        else:
            chosen.add(name)
    if args.no_compile:
        chosen.discard("open-compile")
    bad = [f"{r.name} ({why})" for r in ROWS if r.name in chosen and (why := _unavailable(r, args))]
    if bad:
        parser.error(f"row(s) not available here: {'; '.join(bad)}")
    return [r for r in ROWS if r.name in chosen]


def _rows_help() -> str:
    width = max(len(n) for n in BY_NAME)
    notes = {"cpu": "CPU only", "bf16": "in default and all where bf16 is native or with --all-precisions",
             "policy": "default with --policy"}
    lines = []
    for row in ROWS:
        note = [notes[row.needs]] if row.needs else []
        if not row.default:
            note.append("opt-in")
        lines.append(f"  {row.name:<{width}}  {row.help}" + (f" [{', '.join(note)}]" if note else ""))
    return "rows (--rows):\n" + "\n".join(lines)


def _header(b: Bench, rows: list[Row]) -> str:
    args = b.args
    name = torch.cuda.get_device_name() if b.dev.startswith("cuda") else cpu_name()
    line = f"device: {b.dev} ({name}), torch {torch.__version__}, threads {torch.get_num_threads()}, reference {b.frames} frames"
    if any(r.needs != "policy" for r in rows):
        line += (f"; {args.preset}-size DiT, 10 DDIM steps unless a row says otherwise, encoders "
                 f"{args.vision_backbone or 'DINOv2-base-sized'} / {args.text_encoder or 'CLIP-B-sized'}")
        if not (native_bf16(b.dev) or args.all_precisions):
            line += "; no bf16 DiT or vision encoder rows by default: bf16 is emulated here (--all-precisions times them)"
    if args.policy:
        from lerobot.configs.policies import PreTrainedConfig

        line += f"\ncheckpoint {args.policy}: {describe_checkpoint(PreTrainedConfig.from_pretrained(args.policy))}"
    return line


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, epilog=_rows_help(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", action="append", metavar="NAME[,NAME...]",
                        help="rows or groups (default, all, policy) to measure; listed below")
    parser.add_argument("--policy", default=None, metavar="CKPT",
                        help="a trained FlowDiT checkpoint (pretrained_model folder or Hub id) to time as deployed")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--steps", type=int, default=10, help="timed control steps per row")
    parser.add_argument("--frames", type=int, default=121, help="reference video length")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--preset", default="paper", help="DiT / flow CNN preset of the rows without --policy")
    parser.add_argument("--vision-backbone", default=None)
    parser.add_argument("--text-encoder", default=None)
    parser.add_argument("--no-compile", action="store_true", help="never time the torch.compile row")
    parser.add_argument("--all-precisions", action="store_true",
                        help="time the bf16 vision encoder even where bf16 is emulated (AVX2-only CPUs: minutes)")
    args = parser.parse_args(argv)
    if args.policy:
        from lerobot_policy_flowdit.run import policy_problem

        folder = Path(args.policy)
        if not (folder / "config.json").is_file() and (folder / "pretrained_model" / "config.json").is_file():
            args.policy = str(folder / "pretrained_model")  # a checkpoint step folder: its pretrained_model
        if problem := policy_problem(args.policy):
            parser.error(problem)
    rows = select_rows(parser, args)
    torch.set_num_threads(args.threads)
    bars = transformers_logging.is_progress_bar_enabled()
    transformers_logging.disable_progress_bar()  # transformers' "Loading weights" bars, one per encoder load
    try:
        _run(args, rows)
    finally:
        if bars:
            transformers_logging.enable_progress_bar()
    return 0


def _run(args: argparse.Namespace, rows: list[Row]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        bench = Bench(args, Path(tmp))
        print(_header(bench, rows), flush=True)
        table = None
        with tqdm(rows, desc="rows", unit="row", file=sys.stderr, mininterval=1.0) as bar:
            for row in bar:
                bar.set_postfix_str(row.name)
                lines = row.measure(bench)
                out = [] if row.table == table else ["", TABLES[row.table][0](bench)]
                table = row.table
                out += [TABLES[row.table][1](*cells) for cells in lines]
                tqdm.write("\n".join(out), file=sys.stdout)
                sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main())
