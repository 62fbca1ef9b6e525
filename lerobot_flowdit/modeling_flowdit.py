"""FlowDiT policy: a thin LeRobot policy over the model that holds conditioning, sampling and loss."""

# No `from __future__ import annotations`: LeRobot's tooling reads the `config` annotation of
# `FlowDiTPolicy.__init__` as the config class itself, as its in-tree policies give it.
import copy
import logging
import math
from collections import deque
from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS
from torch import Tensor, nn

from lerobot_flowdit import processor_flowdit  # noqa: F401  (registers the steps a saved pipeline names)
from actionnav import schema
from actionnav.progress import track_progress
from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.dit import ActionDiT, make_dit
from lerobot_flowdit.encoders import (
    ConditionNorm, FlowEncoder, FrozenEncoders, prepare_frames, thumbnail_descriptor,
)
from lerobot_flowdit import sampling
from lerobot_flowdit.dataset_checks import check_actions
from lerobot_flowdit.distill import Teacher, distillation_loss, load_teacher
from lerobot_flowdit.feature_cache import FeatureCache, build_cache
from lerobot_flowdit.frame_cache import FrameCache, build_frame_cache
from lerobot_flowdit.hardware import int8_copy, native_bf16
from lerobot_flowdit.model_card import load_eval_report, make_model_card
from lerobot_flowdit.postprocess import VelocityPostProcess
from lerobot_flowdit.servo import horizontal_offset, image_band

logger = logging.getLogger(__name__)


@dataclass
class ReferenceFeatures:
    """Everything FlowDiT needs from one reference video, computed once per episode.

    vision: (B, T, Dv) DINOv2 features of every frame.
    pairs: gap -> (B, T, Dp) flow-CNN features of the pair (frame i, frame min(i + gap, length - 1));
        gap 0 (with `live_flow`) is open loop's registration pair.
    length: (B,) number of real frames.
    language: (B, Dt) CLIP embedding of the instruction.
    small: (B, T, 3, f, f) frames at the flow CNN's resolution (for the live registration pair).
    thumbs: (B, T, Dth) place descriptors for progress tracking (`thumbnail_descriptor`).
    bands: (B, T, h, w) middle image bands for the heading servo (`servo.image_band`).
    """

    vision: Tensor
    pairs: dict[int, Tensor]
    length: Tensor
    language: Tensor
    small: Tensor
    thumbs: Tensor
    bands: Tensor


@dataclass
class LiveFeatures:
    """What closed loop needs from the live frame: DINOv2 features, flow-resolution pixels, a place descriptor."""

    vision: Tensor | None  # (B, Dv); None where nothing reads it (`FlowDiTModel.live_vision_used`)
    small: Tensor  # (B, 3, f, f)
    thumbs: Tensor  # (B, Dth)
    band: Tensor  # (B, h, w)


class FlowDiTModel(nn.Module):
    """Condition assembly, DDPM loss and DDIM sampling around the action DiT."""

    def __init__(self, config: FlowDiTConfig) -> None:
        super().__init__()
        self.config = config
        self.encoders = FrozenEncoders(config.vision_backbone, config.text_encoder, config.encoder_batch_size,
                                       config.encoder_dtype)
        self.flow = FlowEncoder(config.flow_channels, config.flow_dim, config.flow_cost_volume, config.live_flow)
        self.cond_dim = 2 * self.encoders.vision_dim + config.flow_dim + self.encoders.text_dim
        self.cond_norm = (
            ConditionNorm(self.encoders.vision_dim, config.flow_dim, self.encoders.text_dim)
            if config.normalize_condition else None
        )
        self.dit = make_dit(config, self.cond_dim, config.output_features[ACTION].shape[0])
        action_dim = config.output_features[ACTION].shape[0]
        self.flow_head = nn.Linear(config.flow_dim, config.horizon * action_dim) if config.flow_aux_weight > 0 else None
        self.train_scheduler = sampling.train_scheduler(config)
        self.sample_scheduler = sampling.sample_scheduler(config)
        self.teacher: Teacher | None = None  # distillation only: loaded on the first loss, never saved
        self.cache: FeatureCache | None = None
        self.frames: FrameCache | None = None
        # pairs that start at a past frame are made per window (their first frame may be clamped to the start)
        gaps = {b - a for a, b in zip(config.reference_offsets[:-1], config.reference_offsets[1:], strict=True) if a >= 0}
        self.now = config.reference_offsets.index(0)  # the window's current frame
        # gap 0 (each frame with itself) is the registration pair of open loop, computed once per episode
        self.pair_gaps = sorted(gaps | ({0} if config.live_flow else set()))
        self._drop_sampling_copies()
        self.register_load_state_dict_post_hook(self._drop_sampling_copies)  # new weights: new copies

    def _apply(self, fn, recurse: bool = True):
        super()._apply(fn, recurse)
        self.encoders.apply(fn)
        self._drop_sampling_copies()  # made for the old device
        return self

    # ---- condition -----------------------------------------------------------------------------
    def _flow_frames(self, frames: Tensor) -> Tensor:
        """(..., 3, S, S) normalised -> (..., 3, f, f) at the flow CNN's resolution."""
        size = self.config.flow_image_size
        if frames.shape[-1] == size:
            return frames
        lead = frames.shape[:-3]
        small = F.interpolate(frames.reshape(-1, *frames.shape[-3:]), size=(size, size), mode="area")
        return small.reshape(*lead, 3, size, size)

    def assemble(self, goal_vision: Tensor, goal_flow: Tensor, obs_vision: Tensor, language: Tensor) -> Tensor:
        """Concatenate the four parts into c (B, 2304 by default), zeroing the switched-off ones."""
        cfg = self.config
        if self.cond_norm is not None:
            goal_vision, goal_flow, obs_vision, language = self.cond_norm(goal_vision, goal_flow, obs_vision, language)
        parts = (
            (goal_vision, cfg.use_goal_vision),
            (goal_flow, cfg.use_goal_flow),
            (obs_vision, cfg.use_obs_vision),
            (language, cfg.use_language),
        )
        out = []
        for part, on in parts:
            if not on:
                part = torch.zeros_like(part)
            elif self.training and cfg.modality_dropout > 0:  # drop whole parts per sample, as the ablation does
                keep = torch.rand(part.shape[0], 1, device=part.device) >= cfg.modality_dropout
                part = part * keep.to(part.dtype)
            out.append(part)
        return torch.cat(out, dim=-1)

    def encode_language(self, batch: dict[str, Tensor]) -> Tensor:
        if OBS_LANGUAGE_TOKENS not in batch:
            raise KeyError(
                f"{OBS_LANGUAGE_TOKENS!r} missing: run the batch through FlowDiT's preprocessor "
                "(make_flowdit_pre_post_processors), which tokenises the task string."
            )
        return self.encoders.encode_text(batch[OBS_LANGUAGE_TOKENS], batch.get(OBS_LANGUAGE_ATTENTION_MASK))

    def live_frame(self, batch: dict[str, Tensor]) -> Tensor:
        """(B, 3, S, S) live camera frame of a batch."""
        live = batch[schema.LIVE_IMAGE]
        return live[:, self.now] if live.ndim == 5 else live  # a dataset window's live frame is its current one

    def encode_live(self, batch: dict[str, Tensor]) -> Tensor:
        return self.encoders.encode_images(self.live_frame(batch))  # (B, Dv)

    @property
    def live_vision_used(self) -> bool:
        """Whether anything reads DINOv2 on the live frame: the condition's observation part, or the tracker.
        Without it (`use_obs_vision=false`, `progress_features=thumbnail`) closed loop follows the live view
        through the flow CNN's registration pair, the thumbnails and the servo alone, and skips the encoder."""
        return self.config.use_obs_vision or self.config.progress_features == "vision"

    def encode_live_features(self, batch: dict[str, Tensor]) -> LiveFeatures:
        frame = self.live_frame(batch)
        vision = self.encoders.encode_images(frame) if self.live_vision_used else None
        return LiveFeatures(vision, self._flow_frames(frame), thumbnail_descriptor(frame), image_band(frame))

    def condition_from_window(self, batch: dict[str, Tensor]) -> Tensor:
        """Condition from a dataset batch whose reference window is (B, K, 3, S, S)."""
        return self.assemble(*self.window_parts(batch))

    def window_parts(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The four parts of c (goal vision, goal flow, observation vision, language) for a dataset batch.

        With a feature cache, the frozen features come from it (looked up by the batch's frame and task
        indices) and only the learned flow CNN sees pixels; with a frame cache too, those pixels come
        from it and the batch carries no window at all.
        """
        cfg = self.config
        if self.cache is not None and "index" in batch:
            device = batch["index"].device
            if self.cache.tasks.device != device:
                self.cache = self.cache.to(device)
            idx = self.cache.window(batch["index"].long(), batch["episode_index"].long(),
                                    cfg.reference_offsets)  # (B, K) global frame indices
            vision = self.cache.frames[schema.REFERENCE_IMAGE][idx]  # (B, K, Dv)
            language = self.cache.tasks[batch["task_index"].long()]
            now = idx[:, self.now]
            obs = self.cache.frames[schema.LIVE_IMAGE][now] if cfg.closed_loop else vision[:, self.now]
            if self.frames is not None:
                small = self.frames.read(schema.REFERENCE_IMAGE, idx)  # (B, K, 3, f, f)
                live = self.frames.read(schema.LIVE_IMAGE, now) if cfg.closed_loop and cfg.live_flow else None
                return vision.mean(dim=1), self.flow(small, live, self.now), obs, language
            window = self._window(batch)
        else:
            window = self._window(batch)
            vision = self.encoders.encode_images(window)  # (B, K, Dv)
            language = self.encode_language(batch)
            obs = self.encode_live(batch) if cfg.closed_loop and cfg.use_obs_vision else vision[:, self.now]
        live = self._flow_frames(self.live_frame(batch)) if cfg.closed_loop and cfg.live_flow else None
        flow = self.flow(self._flow_frames(window), live, self.now)  # (B, flow_dim)
        return vision.mean(dim=1), flow, obs, language

    def _window(self, batch: dict[str, Tensor]) -> Tensor:
        window = batch[schema.REFERENCE_IMAGE]
        if window.ndim != 5 or window.shape[1] != len(self.config.reference_offsets):
            raise ValueError(
                f"{schema.REFERENCE_IMAGE} must be (B, {len(self.config.reference_offsets)}, 3, H, W) "
                f"(one frame per reference offset), got {tuple(window.shape)}; load the dataset with the "
                "policy's delta timestamps (lerobot-train does)."
            )
        return window

    def encode_reference(self, video: Tensor, length: Tensor, language: Tensor) -> ReferenceFeatures:
        """(B, T, ...) whole reference video -> per-frame and per-pair features (once per episode)."""
        length = length.reshape(video.shape[0]).to(torch.float64)
        known = length[torch.isfinite(length)]  # a non-finite length is a stop (`select_action`), not an error
        if video.shape[1] == 0 or bool((known < 1).any()):
            raise ValueError(f"the reference video has length 0 (shape {tuple(video.shape)}, lengths "
                             f"{length.tolist()}): give at least one frame, e.g. Stage I's accepted clip")
        if bool((known > video.shape[1]).any()):
            raise ValueError(f"reference_length {known.max().item():g} is longer than the reference video's "
                             f"{video.shape[1]} frames: give the number of real frames (padding excluded)")
        frames = prepare_frames(video, self.config.image_size)  # (B, T, 3, S, S)
        b, t = frames.shape[:2]
        length = torch.nan_to_num(length, nan=t, posinf=t, neginf=t).long().clamp(1, t).to(frames.device)
        # Frames past the longest reference are padding (the env repeats the last frame up to its episode cap) and
        # no step reads their features (every index is clamped to length - 1): DINOv2 sees each real frame once.
        longest = int(length.max())
        vision = self.encoders.encode_images(frames[:, :longest])  # (B, longest, Dv)
        vision = torch.cat([vision, vision[:, -1:].expand(-1, t - longest, -1)], dim=1)  # (B, T, Dv)
        small = self._flow_frames(frames)  # (B, T, 3, f, f)
        steps = torch.arange(t, device=frames.device)
        pairs = {}
        for gap in self.pair_gaps:
            partner = torch.minimum(steps[None] + gap, (length - 1)[:, None])  # (B, T)
            second = small[torch.arange(b, device=frames.device)[:, None], partner]  # (B, T, 3, f, f)
            feats = self.flow.pair_features(small.flatten(0, 1), second.flatten(0, 1))
            pairs[gap] = feats.view(b, t, -1)
        return ReferenceFeatures(vision=vision, pairs=pairs, length=length, language=language, small=small,
                                 thumbs=thumbnail_descriptor(frames), bands=image_band(frames))

    def condition_at(self, ref: ReferenceFeatures, position: Tensor, obs_vision: Tensor | None,
                     live_small: Tensor | None = None, rows: Tensor | None = None) -> Tensor:
        """Condition for the reference window starting at `position` (N,) along the cached video.

        `obs_vision` / `live_small`: the live frame's DINOv2 features and flow-resolution pixels (closed
        loop); without them the reference's own frame at `position` stands in (open loop). `rows` (N,):
        the reference (batch row of `ref`) of each condition, repeats allowed; by default row i for i.
        """
        if rows is None:
            rows = torch.arange(position.shape[0], device=position.device)
        offsets = torch.tensor(self.config.reference_offsets, device=position.device)
        # clamped to the video like a dataset window to its episode
        idx = (position[:, None] + offsets[None]).clamp(min=0).minimum((ref.length[rows] - 1)[:, None])  # (N, K)
        vision = ref.vision[rows[:, None], idx]  # (N, K, Dv)
        pairs = []
        for k, (a, b) in enumerate(zip(self.config.reference_offsets[:-1], self.config.reference_offsets[1:], strict=True)):
            if a >= 0:  # precomputed once per episode: (frame i, frame min(i + gap, length - 1))
                pairs.append(ref.pairs[b - a][rows, idx[:, k]])
            else:
                pairs.append(self.flow.pair_features(ref.small[rows, idx[:, k]], ref.small[rows, idx[:, k + 1]]))
        pair_feats = torch.stack(pairs, dim=1)  # (N, K-1, Dp)
        now = idx[:, self.now]
        obs = vision[:, self.now] if obs_vision is None else obs_vision
        registration = None
        if self.flow.registration is not None:
            registration = (ref.pairs[0][rows, now] if live_small is None or not self.config.use_registration
                            else self.flow.pair_features(live_small, ref.small[rows, now]))
        return self.assemble(vision.mean(dim=1), self.flow.pool(pair_feats, registration), obs, ref.language[rows])

    # ---- diffusion -----------------------------------------------------------------------------
    def compute_loss(self, batch: dict[str, Tensor]) -> Tensor:
        """DDPM MSE (on the noise, or on the action block for `prediction_type='sample'`) over
        `num_noise_samples` (t, noise) draws per sample; padded steps do not count. With a
        `distill_teacher`, the distillation loss instead."""
        if self.config.distill_teacher is not None:
            return self._distillation_loss(batch)
        k = self.config.num_noise_samples
        parts = self.window_parts(batch)
        cond = self.assemble(*parts).repeat_interleave(k, dim=0)  # (B*k, C): encoders run once
        actions = batch[ACTION].repeat_interleave(k, dim=0)  # (B*k, H, A)
        noise = torch.randn_like(actions)
        t = torch.randint(0, self.config.num_train_timesteps, (actions.shape[0],), device=actions.device)
        noisy = self.train_scheduler.add_noise(actions, noise, t)
        target = actions if self.config.prediction_type == "sample" else noise
        loss = self._masked_mean(F.mse_loss(self.dit(noisy, t, cond), target, reduction="none"),
                                 batch.get("action_is_pad"), k)  # (B*k, H, A) -> scalar
        if self.flow_head is not None:  # the ego-motion embedding regresses the action block directly
            target = batch[ACTION]
            aux = F.mse_loss(self.flow_head(parts[1]).view_as(target), target, reduction="none")
            loss = loss + self.config.flow_aux_weight * self._masked_mean(aux, batch.get("action_is_pad"), 1)
        return loss

    def _distillation_loss(self, batch: dict[str, Tensor]) -> Tensor:
        if self.teacher is None:
            self.teacher = load_teacher(self.config.distill_teacher, self)  # a dataclass: not a submodule
        with torch.no_grad():  # the teacher's condition, frozen: no modality dropout, no statistics update
            training = self.training
            self.eval()
            cond = self.assemble(*self.window_parts(batch))
            self.train(training)
        return distillation_loss(self.dit, self.sample_scheduler, self.teacher, cond, self.config.horizon,
                                 self.config.num_noise_samples, self.config.inference_noise_scale)

    def _masked_mean(self, loss: Tensor, pad: Tensor | None, repeats: int) -> Tensor:
        if self.config.do_mask_loss_for_padding and pad is not None:
            valid = (~pad).repeat_interleave(repeats, dim=0).unsqueeze(-1).to(loss.dtype)  # (N, H, 1)
            return (loss * valid).sum() / (valid.sum() * loss.shape[-1]).clamp_min(1.0)
        return loss.mean()

    def train(self, mode: bool = True):
        self._drop_sampling_copies()  # weights may change: the low-precision copy is rebuilt on the next sample
        return super().train(mode)

    def _drop_sampling_copies(self, *_) -> None:
        object.__setattr__(self, "_fast", None)
        object.__setattr__(self, "_compiled", None)

    def _sampling_dit(self) -> ActionDiT:
        """The DiT used for sampling: itself, or a copy in `inference_dtype`, made once (never saved or trained)."""
        dtype = self.config.inference_dtype
        if dtype == "float32":
            return self.dit
        if getattr(self, "_fast", None) is None:
            if dtype == "int8":
                fast = int8_copy(self.dit, "inference_dtype")
            else:  # bf16 weights stored once: no per-call cast of every weight as under autocast
                fast = copy.deepcopy(self.dit).to(torch.bfloat16)
            object.__setattr__(self, "_fast", fast.eval())
        return self._fast

    def _sampler(self):
        """`sampling.ddim`, or its `torch.compile`d form (one CUDA graph for the whole loop on CUDA)."""
        if not self.config.compile_sampler:
            return sampling.ddim
        if getattr(self, "_compiled", None) is None:
            cuda = next(self.dit.parameters()).device.type == "cuda"
            object.__setattr__(self, "_compiled", torch.compile(
                sampling.ddim, mode="reduce-overhead" if cuda else None, dynamic=False))
        return self._compiled

    @torch.no_grad()
    def sample(self, cond: Tensor, noise: Tensor | None = None) -> Tensor:
        """Deterministic DDIM from N(0, I) to an action block (B, H, A) in normalised units."""
        if noise is None:  # the initial noise, scaled by the sampling temperature (0: the deterministic mode)
            noise = self.config.inference_noise_scale * torch.randn(
                cond.shape[0], self.config.horizon, self.dit.final.linear.out_features, device=cond.device)
        dit = self._sampling_dit()
        dtype = dit.pos_embed.dtype  # a parameter quantization leaves alone: bf16 in the bf16 copy, else fp32
        # clone: a CUDA graph's output buffer is overwritten by its next replay
        steps = tuple(int(t) for t in self.sample_scheduler.timesteps)  # Python ints: one graph when compiled
        return self._sampler()(dit, self.sample_scheduler, cond.to(dtype), noise, steps).clone()


class FlowDiTPolicy(PreTrainedPolicy):
    """LeRobot plumbing for FlowDiT: action queue, per-episode reference cache, receding horizon."""

    config_class = FlowDiTConfig
    name = "flowdit"
    # FSDP wraps each DiT block on its own (accelerate reads `_no_split_modules`).
    _no_split_modules = ["DiTBlock"]

    def __init__(self, config: FlowDiTConfig, dataset_meta=None, **kwargs) -> None:
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.model = FlowDiTModel(config)
        if dataset_meta is not None:  # made for training: a NaN action would train a NaN model
            check_actions(dataset_meta.root)
        if config.use_feature_cache and dataset_meta is not None:
            self.model.cache = build_cache(
                dataset_meta.root, dataset_meta.repo_id, config.vision_backbone, config.text_encoder,
                config.image_size, config.encoder_batch_size, config.tokenizer_max_length,
            )
        if config.use_frame_cache and dataset_meta is not None:
            self.model.frames = build_frame_cache(dataset_meta.root, dataset_meta.repo_id, config.flow_image_size,
                                                  config.image_size)
        if config.use_amp and (config.device or "cpu").startswith("cpu") and not native_bf16("cpu"):
            logger.warning("use_amp=true on a CPU without bf16 instructions (AMX / AVX-512 BF16): autocast is "
                           "emulated there and much slower than fp32; pass --policy.use_amp=false")
        if config.distill_teacher is not None:  # only the DiT learns; the condition stays the teacher's
            for name, param in self.model.named_parameters():
                param.requires_grad_(name.startswith("dit."))
        self.postprocess = VelocityPostProcess(config.ema_alpha, config.yaw_scale, config.action_limit)
        self.reset()

    def generate_model_card(self, dataset_repo_id, model_type, license, tags, cfg=None, dataset_meta=None):
        """FlowDiT's own card: architecture, training data and (if `config.eval_report`) eval results."""
        card = make_model_card(
            self.config, sum(p.numel() for p in self.model.parameters()), dataset_repo_id,  # encoders are not submodules
            dataset_info=dataset_meta.info if dataset_meta is not None else None,
            eval_report=load_eval_report(self.config.eval_report), license=license, tags=tags,
        )
        card.validate()
        return card

    def get_optim_params(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self) -> None:
        """Forget the episode: queued actions, the reference cache, the clock and the smoother."""
        self._actions: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        self._reference: ReferenceFeatures | None = None
        self._step = 0
        self._position: Tensor | None = None
        self._servo: Tensor | None = None
        self.last_chunk: Tensor | None = None
        self.postprocess.reset()

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        loss = self.model.compute_loss(batch)
        value = loss.item()
        if not math.isfinite(value):  # stop before the optimiser spreads it and a checkpoint saves it
            raise FloatingPointError(f"non-finite training loss ({value}) on a batch with {_batch_origin(batch)}; "
                                     "check those rows of the dataset (actions, frames) and its feature cache")
        return loss, {"loss": value}

    def _reference_for(self, batch: dict[str, Tensor]) -> ReferenceFeatures:
        if self._reference is not None and self.config.cache_reference_features:
            return self._reference
        video = batch[schema.REFERENCE_VIDEO]
        length = batch.get(schema.REFERENCE_LENGTH)
        if length is None:
            length = torch.full((video.shape[0],), video.shape[1], device=video.device)
        self._reference = self.model.encode_reference(video, length, self.model.encode_language(batch))
        return self._reference

    def _position_for(self, ref: ReferenceFeatures, live: LiveFeatures | None) -> Tensor:
        """Index into the reference where the window starts: the clock, or tracked progress."""
        clock = torch.full_like(ref.length, self._step)
        if live is None or not self.config.track_progress:
            return torch.minimum(clock, ref.length - 1)
        if self._position is None:  # the first frame of the reference is where the robot starts
            self._position = torch.zeros_like(ref.length)
            return self._position
        if self.config.progress_features == "thumbnail":
            ref_desc, live_desc = ref.thumbs, live.thumbs
        else:  # compare centred DINOv2 features: the component all frames share says nothing
            ref_desc, live_desc = ref.vision, live.vision
            if self.model.cond_norm is not None:
                standardize = self.model.cond_norm.obs_vision
                ref_desc, live_desc = standardize(ref_desc), standardize(live_desc)
        self._position = track_progress(self._position, ref_desc, live_desc, ref.length,
                                        self.config.progress_search, self.config.progress_prior)
        return self._position

    def _condition(self, batch: dict[str, Tensor]) -> Tensor:
        if schema.REFERENCE_VIDEO not in batch:
            return self.model.condition_from_window(batch)
        ref = self._reference_for(batch)
        live = self.model.encode_live_features(batch) if self.config.closed_loop else None
        position = self._position_for(ref, live)
        if live is None:
            return self.model.condition_at(ref, position, None)
        if self.config.servo_gain > 0:  # steer the live view onto the reference frame at the tracked progress
            rows = torch.arange(position.shape[0], device=position.device)
            self._servo = self.config.servo_gain * horizontal_offset(live.band, ref.bands[rows, position])
        return self.model.condition_at(ref, position, live.vision, live.small)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """(B, H, A) normalised action block for the current step (no post-processing)."""
        return self.model.sample(self._condition(batch), noise=noise)

    @torch.no_grad()
    def open_loop_commands(self, batch: dict[str, Tensor], chunk: int = 128) -> Tensor:
        """Whole reference video -> (B, T, A) executed commands, all control steps sampled as one batch.

        Gives what `select_action` would execute step by step in open loop (one plan per step, its first
        action, then post-processing), but shares the DiT weights across steps, which is much faster.
        """
        self.reset()
        ref = self._reference_for(batch)
        b, t = ref.vision.shape[:2]
        positions = torch.arange(t, device=ref.length.device).repeat(b)  # (B*T,)
        rows = torch.arange(b, device=positions.device).repeat_interleave(t)
        firsts = []
        for sl in torch.arange(b * t, device=positions.device).split(chunk):
            cond = self.model.condition_at(ref, positions[sl], None, rows=rows[sl])
            firsts.append(self.model.sample(cond)[:, 0])
        plan = torch.cat(firsts).view(b, t, -1)  # (B, T, A)
        executed = torch.stack([self.postprocess(plan[:, i]) for i in range(t)], dim=1)
        self.reset()
        return executed

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """Receding horizon: plan H steps, execute the first n_action_steps, then re-plan."""
        batch = {k: v for k, v in batch.items() if k != ACTION}
        if not self._actions:
            chunk = self.predict_action_chunk(batch, noise=noise)
            self.last_chunk = chunk  # (B, H, A) the latest plan, for visualisation
            self._actions.extend(chunk[:, : self.config.n_action_steps].transpose(0, 1))
        self._step += 1
        action = self._actions.popleft()
        if self._servo is not None:  # heading correction (closed loop with servo_gain > 0), in normalised omega
            action = action.clone()
            action[:, 2] = action[:, 2] + self._servo.to(action.dtype)
        length = batch.get(schema.REFERENCE_LENGTH)
        if isinstance(length, Tensor) and not bool(torch.isfinite(length).all()):
            # a non-finite reference length: those rows stop (post-processing turns NaN into a counted stop)
            bad = ~torch.isfinite(length.reshape(-1)).to(action.device)
            action = torch.where(bad[:, None], torch.full_like(action, float("nan")), action)
        return self.postprocess(action)


def _batch_origin(batch: dict[str, Tensor]) -> str:
    """'episodes [..], frames [..]' of a training batch, for error messages."""
    parts = [f"{key.removesuffix('_index')}s {batch[key].flatten().tolist()}" for key in ("episode_index", "frame_index")
             if isinstance(batch.get(key), Tensor)]
    return ", ".join(parts) or "no episode or frame index"
