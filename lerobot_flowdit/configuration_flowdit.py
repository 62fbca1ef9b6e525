"""Configuration of FlowDiT, the flow-constrained diffusion transformer of Stage II (paper III-C)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig, DiffuserSchedulerConfig

from actionnav import schema

# Named model sizes: (blocks, hidden, heads). "paper" is Table I; the others are for CPU demos and tests.
MODEL_PRESETS: dict[str, tuple[int, int, int]] = {
    "paper": (8, 512, 8),
    "small": (4, 256, 4),
    "tiny": (2, 64, 2),
}
# Learned flow CNN widths per preset: the paper's ~5.2M-parameter encoder and smaller ones.
FLOW_PRESETS: dict[str, tuple[int, ...]] = {
    "paper": (64, 128, 256, 512),
    "small": (32, 64, 128, 256),
    "tiny": (8, 16, 32, 64),
}


@PreTrainedConfig.register_subclass("flowdit")
@dataclass
class FlowDiTConfig(PreTrainedConfig):
    """FlowDiT: (V_goal, [I_t], L) -> a block of H velocity commands (vx, vy, omega) in [-1, 1].

    Condition c = goal vision (frozen DINOv2 on the reference window) || goal flow (learned CNN on
    consecutive window frame pairs) || observation vision (DINOv2 on the live frame, or on the
    reference's time-aligned frame in open loop) || language (frozen CLIP text). With the default
    backbones that is 768 + 256 + 768 + 512 = 2304.

    Args:
        horizon: actions predicted per call (H).
        n_action_steps: actions executed before re-planning; 1 is the paper's receding horizon.
        reference_offsets: frames of the reference video, relative to the current position along it,
            that form the goal window; consecutive offsets form the flow CNN's frame pairs. 0 (the
            current frame) is one of them; a negative offset is a past frame (the first frame before
            the start), whose pair shows how the robot moves now, which the command changes.
        vision_backbone / text_encoder: `from_pretrained` names or local paths of the frozen encoders.
        model_preset: DiT and flow-CNN size ("paper", "small", "tiny"); `n_layers`, `hidden_dim`,
            `n_heads` override it when set.
        normalize_condition: standardise the frozen parts of c with running statistics (saved with the
            checkpoint) and LayerNorm the flow embedding, so that no part dominates by scale alone.
        inference_noise_scale: temperature of the initial DDIM noise; 1 samples the learned distribution,
            lower values move towards its deterministic mode (0), trading diversity for steadier commands.
        flow_cost_volume: feed the flow CNN's pair features with the pair's regional correlation volume.
        flow_aux_weight: weight of an auxiliary MSE that regresses the action block from the flow
            embedding alone (0 disables it); it trains the flow encoder with a direct ego-motion signal.
        num_noise_samples: (t, noise) draws per training sample; the condition (encoders, flow CNN) is
            computed once and shared, so more draws lower the variance of the gradient that reaches
            the conditioning at little cost.
        closed_loop: condition on the live camera frame (`observation.images.front`).
        track_progress: in closed loop, estimate where along the reference the robot is from the live
            frame instead of trusting the clock.
        progress_search / progress_prior: how many reference frames ahead the tracker looks, and the
            cosine-similarity penalty per frame of departure from advancing one frame per step.
        progress_features: what the tracker compares: "vision" (standardised DINOv2 features) or
            "thumbnail" (patch-normalised grey thumbnails, SeqSLAM-style; needs no trained weights).
        servo_gain: closed-loop heading correction added to omega (normalised units per image width of
            horizontal offset between the live view and the reference frame at the tracked progress,
            teach-and-repeat style); 0 leaves steering to the network alone.
        live_flow: give the flow encoder a registration pair (live frame, reference frame at the
            robot's progress), so closed loop sees how far it is off the reference; in open loop the
            pair is the reference frame with itself.
        use_registration: at inference, feed the live registration pair (False: the reference frame with
            itself, as in open loop: the ablation of what the pair adds to a `live_flow` checkpoint).
        use_goal_vision / use_goal_flow / use_obs_vision / use_language: modality switches; a switched
            off modality is zeroed in the condition, so one checkpoint runs the whole ablation table.
        modality_dropout: in training, zero each part of c for this share of samples, so the model learns
            to act on every part alone and the zeroed-modality ablation stays in distribution.
        cache_reference_features: encode a fixed reference video once per episode, not once per step.
        use_feature_cache: in training, read the frozen encoders' features of every frame and task from
            a cache beside the dataset (built on first use) instead of running the encoders.
        use_frame_cache: in training, also read the flow CNN's pixels (reference window and live frame at
            `flow_image_size`, uint8, memory-mapped) from a cache beside the dataset (built on first use);
            with both caches the dataset no longer loads observation windows, so a step decodes no
            window of video (needs `use_feature_cache`).
        inference_dtype: precision of the DiT when sampling: "float32"; "bfloat16" (a copy of the DiT stored
            in bf16, made once, not a cast under autocast on every call); "int8" (dynamically quantized
            linears, CPU only). Training always uses the fp32 weights.
        encoder_dtype: the same for the frozen vision encoder at inference (the reference video and the
            live frame): "float32", "bfloat16" (weights stored in bf16) or "int8" (CPU only). Training
            features (and the feature cache) stay fp32, so a lower precision here shifts the condition
            slightly off what the DiT was trained on: `benchmarks/bench_flowdit.py` measures by how much.
        compile_sampler: run the DDIM loop through `torch.compile` (compiled on the first control step; on
            CUDA with mode "reduce-overhead", which captures the whole loop in one CUDA graph).
        prediction_type / timestep_spacing: what the DiT predicts ("epsilon", or "sample": the action block)
            and where DDIM's `num_inference_steps` sit among the training timesteps ("leading": T/n apart
            from 0, the default; "trailing": from T-1 down, which few steps need).
        distill_teacher: a trained FlowDiT checkpoint (its `pretrained_model` folder) whose DDIM sampler this
            run distils into `num_inference_steps` steps: the student, loaded from the same checkpoint with
            `--policy.path`, trains its DiT alone to give from each noise draw the action block the
            teacher gives from it (lerobot_flowdit/distill.py).
        ema_alpha / yaw_scale / action_limit: post-processing of executed commands (EMA smoothing
            weight on the previous command, omega gain, clamp in normalised units).
    """

    n_obs_steps: int = 1
    horizon: int = 8
    n_action_steps: int = 1
    reference_offsets: tuple[int, ...] = (0, 2, 4, 6, 8)

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,  # images are normalised for the backbone by our own step
            "STATE": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    # Frozen encoders.
    vision_backbone: str = "facebook/dinov2-base"
    text_encoder: str = "openai/clip-vit-base-patch32"
    tokenizer_max_length: int = 77
    image_size: int = schema.IMAGE_SIZE
    flow_image_size: int = 112
    encoder_batch_size: int = 32
    use_feature_cache: bool = False
    use_frame_cache: bool = False

    # Learned parts.
    model_preset: str = "paper"
    n_layers: int | None = None
    hidden_dim: int | None = None
    n_heads: int | None = None
    mlp_ratio: float = 4.0
    dropout: float = 0.0
    flow_dim: int = 256
    flow_cost_volume: bool = True
    normalize_condition: bool = True

    # Diffusion (DDPM training, DDIM inference).
    num_train_timesteps: int = 100
    beta_start: float = 1e-4
    beta_end: float = 2e-2
    # The paper's linear 1e-4..2e-2 over 100 steps ends at alpha_bar = 0.37: training never sees pure noise
    # although sampling starts from it. The cosine schedule reaches ~0; "linear" gives the paper's setting.
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    num_inference_steps: int = 10
    timestep_spacing: str = "leading"
    inference_noise_scale: float = 1.0
    num_noise_samples: int = 8
    flow_aux_weight: float = 1.0
    clip_sample: bool = True
    clip_sample_range: float = 1.0
    do_mask_loss_for_padding: bool = True
    distill_teacher: str | None = None

    # Execution modes.
    closed_loop: bool = False
    track_progress: bool = True
    progress_search: int = 6
    progress_prior: float = 0.02
    progress_features: str = "vision"
    live_flow: bool = True
    use_registration: bool = True
    servo_gain: float = 2.0
    use_goal_vision: bool = True
    use_goal_flow: bool = True
    use_obs_vision: bool = True
    use_language: bool = True
    modality_dropout: float = 0.1
    cache_reference_features: bool = True
    inference_dtype: str = "float32"
    encoder_dtype: str = "float32"
    compile_sampler: bool = False

    # Post-processing of executed commands.
    ema_alpha: float = 0.25
    yaw_scale: float = 1.0
    action_limit: float = 1.0

    # Hub: an actionnav_metrics.json (from lerobot-eval + `python -m actionnav.envs.report`) for the card.
    eval_report: str | None = None

    # Optimiser (Table I: AdamW, lr 1e-4).
    optimizer_lr: float = 1e-4
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_eps: float = 1e-8
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 1.0
    scheduler_name: str = "cosine"
    scheduler_warmup_steps: int = 100

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.model_preset not in MODEL_PRESETS:
            raise ValueError(
                f"model_preset={self.model_preset!r} is unknown; choose one of {sorted(MODEL_PRESETS)}."
            )
        layers, hidden, heads = MODEL_PRESETS[self.model_preset]
        self.n_layers = self.n_layers or layers
        self.hidden_dim = self.hidden_dim or hidden
        self.n_heads = self.n_heads or heads
        if self.hidden_dim % self.n_heads:
            raise ValueError(
                f"hidden_dim={self.hidden_dim} is not divisible by n_heads={self.n_heads}; "
                "pick n_heads that divides hidden_dim."
            )
        if not 1 <= self.n_action_steps <= self.horizon:
            raise ValueError(
                f"n_action_steps={self.n_action_steps} must be in [1, horizon={self.horizon}]; "
                "lower n_action_steps or raise horizon."
            )
        offsets = tuple(self.reference_offsets)
        if len(offsets) < 2 or list(offsets) != sorted(set(offsets)) or 0 not in offsets:
            raise ValueError(
                f"reference_offsets={offsets} must be at least two distinct, increasing frame offsets that "
                "include 0, the current frame (the flow CNN needs consecutive pairs), e.g. (0, 2, 4, 6, 8) or "
                "(-2, 0, 2, 4, 6, 8) with a past frame."
            )
        self.reference_offsets = offsets
        if not 0 < self.beta_start < self.beta_end < 1:
            raise ValueError(
                f"beta_start={self.beta_start}, beta_end={self.beta_end}: need 0 < beta_start < beta_end < 1."
            )
        if self.prediction_type not in ("epsilon", "sample"):
            raise ValueError(f"prediction_type={self.prediction_type!r}: use 'epsilon' (the noise) or 'sample' "
                             "(the action block itself, as a distilled few-step sampler predicts).")
        if not 1 <= self.num_inference_steps <= self.num_train_timesteps:
            raise ValueError(
                f"num_inference_steps={self.num_inference_steps} must be in [1, num_train_timesteps="
                f"{self.num_train_timesteps}]."
            )
        if self.timestep_spacing not in ("leading", "trailing"):
            raise ValueError(f"timestep_spacing={self.timestep_spacing!r}: use 'leading' or 'trailing'.")
        first = (self.num_train_timesteps // self.num_inference_steps) * (self.num_inference_steps - 1)
        if self.timestep_spacing == "leading" and first < 0.75 * self.num_train_timesteps:
            raise ValueError(
                f"num_inference_steps={self.num_inference_steps} with timestep_spacing='leading' starts DDIM at "
                f"t={first} of {self.num_train_timesteps}, far below the pure noise it starts from; pass "
                "--policy.timestep_spacing=trailing."
            )
        if self.distill_teacher is not None and (self.prediction_type != "sample" or self.timestep_spacing != "trailing"):
            raise ValueError(
                "distill_teacher is set: the few-step student predicts the action block from the noisiest step on, so "
                "pass --policy.prediction_type=sample --policy.timestep_spacing=trailing (and num_inference_steps 1 or 2)."
            )
        if self.progress_search < 1 or self.progress_prior < 0:
            raise ValueError(f"progress_search={self.progress_search} must be >= 1 and progress_prior="
                             f"{self.progress_prior} >= 0.")
        if self.servo_gain < 0:
            raise ValueError(f"servo_gain={self.servo_gain} must be >= 0; 0 disables the heading servo.")
        if self.progress_features not in ("vision", "thumbnail"):
            raise ValueError(f"progress_features={self.progress_features!r}: use 'vision' or 'thumbnail'.")
        if not 0.0 <= self.modality_dropout < 1.0:
            raise ValueError(f"modality_dropout={self.modality_dropout} must be in [0, 1); 0 disables it.")
        if not 0.0 <= self.inference_noise_scale <= 1.0:
            raise ValueError(f"inference_noise_scale={self.inference_noise_scale} must be in [0, 1].")
        if self.flow_aux_weight < 0:
            raise ValueError(f"flow_aux_weight={self.flow_aux_weight} must be >= 0; 0 disables the auxiliary loss.")
        if self.num_noise_samples < 1:
            raise ValueError(f"num_noise_samples={self.num_noise_samples} must be >= 1 (1 is plain DDPM training).")
        if not any((self.use_goal_vision, self.use_goal_flow, self.use_obs_vision, self.use_language)):
            raise ValueError(
                "All modality switches (use_goal_vision, use_goal_flow, use_obs_vision, use_language) are "
                "off, so the policy would be unconditioned; turn at least one on."
            )
        if not 0.0 <= self.ema_alpha < 1.0:
            raise ValueError(f"ema_alpha={self.ema_alpha} must be in [0, 1); 0 disables smoothing.")
        if not 0.0 < self.action_limit <= 1.0:
            raise ValueError(f"action_limit={self.action_limit} must be in (0, 1] (normalised units).")
        for name in ("inference_dtype", "encoder_dtype"):
            if getattr(self, name) not in ("float32", "bfloat16", "int8"):
                raise ValueError(f"{name}={getattr(self, name)!r}: use 'float32', 'bfloat16' or 'int8' (CPU only).")
        if self.compile_sampler and self.inference_dtype == "int8":
            raise ValueError("compile_sampler=True does not apply to inference_dtype='int8' (quantized kernels are "
                             "not compiled); use 'float32' or 'bfloat16' with it.")
        if self.use_frame_cache and not self.use_feature_cache:
            raise ValueError(
                "use_frame_cache=True needs use_feature_cache=True: the frozen encoders' features of the window "
                "come from the feature cache once the dataset no longer loads windows of frames."
            )
        if self.flow_image_size > self.image_size:
            raise ValueError(
                f"flow_image_size={self.flow_image_size} exceeds image_size={self.image_size}; lower it."
            )

    @property
    def flow_channels(self) -> tuple[int, ...]:
        return FLOW_PRESETS[self.model_preset]

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> DiffuserSchedulerConfig:
        return DiffuserSchedulerConfig(name=self.scheduler_name, num_warmup_steps=self.scheduler_warmup_steps)

    def validate_features(self) -> None:
        if schema.REFERENCE_IMAGE not in self.input_features:
            raise ValueError(
                f"FlowDiT needs the reference video as input feature {schema.REFERENCE_IMAGE!r}; the dataset "
                "has " + ", ".join(sorted(self.input_features)) + ". Build it with "
                "`python -m actionnav.datasets.build_sim` or one of the converters."
            )
        if self.closed_loop and schema.LIVE_IMAGE not in self.input_features:
            raise ValueError(
                f"closed_loop=True needs the live camera {schema.LIVE_IMAGE!r} among the input features; "
                "set --policy.closed_loop=false for open-loop execution."
            )
        if schema.ACTION not in self.output_features:
            raise ValueError(f"FlowDiT predicts {schema.ACTION!r}; it is missing from the output features.")

    @property
    def observation_delta_indices(self) -> list[int] | None:
        # With both training caches the window is looked up by frame index, not loaded by the dataset.
        return None if self.use_frame_cache else list(self.reference_offsets)

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None
