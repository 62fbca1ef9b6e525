"""Encoders behind FlowDiT's condition: frozen DINOv2 and CLIP text, and the learned flow CNN."""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn
from transformers import AutoModel, CLIPTextModelWithProjection

from actionnav.progress import grey, local_contrast, thumbnail_descriptor  # noqa: F401  (shared with the envs)
from lerobot_flowdit.hardware import int8_copy

# DINOv2 was trained on ImageNet-normalised inputs.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def prepare_frames(frames: Tensor, size: int) -> Tensor:
    """RGB frames -> (..., 3, size, size), ImageNet-normalised, by one rule wherever frames enter the model.

    - Layout: the colour axis is the last one (..., H, W, 3) or third from last (..., 3, H, W); a colour axis
      of another size (grey, RGBA) is refused, naming the fix.
    - Scale, per frame and from its values, never from its layout: uint8 is 0..255; a float frame whose
      largest value exceeds 1 is 0..255 (LeRobot hands env arrays over as float), otherwise 0..1. Values
      outside [0, 255] are refused. NaN and inf pass through, so that a corrupt frame ends as a stop command.
    """
    if frames.ndim < 3:
        raise ValueError(f"expected RGB frames (..., H, W, 3) or (..., 3, H, W), got shape {tuple(frames.shape)}")
    if frames.shape[-3] != 3 and frames.shape[-1] == 3:
        frames = frames.movedim(-1, -3)
    elif frames.shape[-3] != 3:
        raise ValueError(f"frames of shape {tuple(frames.shape)} have no 3-channel colour axis (first or last); "
                         "convert grey or RGBA frames to RGB first")
    lead = frames.shape[:-3]
    if frames.dtype == torch.uint8:
        x = frames.reshape(-1, *frames.shape[-3:]).float() / 255.0  # (N, 3, H, W)
    else:
        x = frames.reshape(-1, *frames.shape[-3:]).float()
        finite = torch.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
        peak = finite.amax(dim=(1, 2, 3), keepdim=True)
        if x.numel() and (finite.amin() < 0.0 or peak.max() > 255.0):
            raise ValueError(f"frame values span [{finite.amin().item():.3g}, {peak.max().item():.3g}]; "
                             "give uint8 frames or floats in [0, 1] or [0, 255]")
        x = torch.where(peak > 1.0, x / 255.0, x)
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    mean = x.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = x.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return ((x - mean) / std).reshape(*lead, 3, size, size)


def load_by_name(model_cls, name: str, what: str, flag: str):
    """`model_cls.from_pretrained(name)`; a failure names the command-line flag that chose `name`."""
    try:
        return model_cls.from_pretrained(name)
    except OSError as err:
        raise OSError(
            f"Could not load the {what} {name!r} ({flag}): {err}. "
            "Give a Hub name that is in your cache or a local directory saved with save_pretrained."
        ) from err


class FrozenEncoders:
    """DINOv2 (images) and CLIP (text), loaded by name with `from_pretrained` and never trained.

    Deliberately not an `nn.Module`: the encoders stay out of `parameters()` (so no optimizer ever
    sees them) and out of `state_dict()` (checkpoints hold only the trainable 43M parameters).
    The owning module forwards `.to()` here.
    """

    def __init__(self, vision_name: str, text_name: str, batch_size: int = 32, vision_dtype: str = "float32") -> None:
        self.vision = load_by_name(AutoModel, vision_name, "vision backbone", "--policy.vision_backbone")
        self.text = load_by_name(CLIPTextModelWithProjection, text_name, "CLIP text encoder",
                                 "--policy.text_encoder")
        for model in (self.vision, self.text):
            model.eval().requires_grad_(False)
        self.batch_size = batch_size
        self.vision_dtype = vision_dtype  # "float32", "bfloat16" (weights stored so) or "int8" (CPU, made lazily)
        if vision_dtype == "bfloat16":
            self.vision.to(torch.bfloat16)
        self._int8: nn.Module | None = None

    @property
    def vision_dim(self) -> int:
        return int(self.vision.config.hidden_size)

    @property
    def text_dim(self) -> int:
        return int(self.text.config.projection_dim)

    def apply(self, fn) -> None:
        """Mirror `nn.Module._apply` (device/dtype moves) onto the frozen models."""
        self.vision._apply(fn)
        self.text._apply(fn)
        self._int8 = None  # quantized for the old device

    def _vision_model(self) -> nn.Module:
        if self.vision_dtype != "int8":
            return self.vision
        if self._int8 is None:
            self._int8 = int8_copy(self.vision, "encoder_dtype")
        return self._int8

    @torch.no_grad()
    def encode_images(self, images: Tensor) -> Tensor:
        """(..., 3, S, S) normalised -> (..., vision_dim) CLS features, in chunks to bound memory."""
        lead = images.shape[:-3]
        flat = images.reshape(-1, *images.shape[-3:])
        model = self._vision_model()
        dtype = next(model.parameters()).dtype
        feats = []
        for chunk in flat.split(self.batch_size):
            out = model(pixel_values=chunk.to(dtype))
            pooled = getattr(out, "pooler_output", None)
            feats.append((pooled if pooled is not None else out.last_hidden_state[:, 0]).float())
        return torch.cat(feats).reshape(*lead, -1)

    @torch.no_grad()
    def encode_text(self, input_ids: Tensor, attention_mask: Tensor | None) -> Tensor:
        """Token ids (B, L) -> (B, text_dim) projected CLIP text embeddings."""
        out = self.text(input_ids=input_ids.long(), attention_mask=attention_mask)
        return out.text_embeds.float()


class CostVolume(nn.Module):
    """Correlation of two frames at a grid of displacements, averaged per image region (FlowNetC-style).

    For each of `regions` x `regions` cells the result says how well the second frame matches the
    first shifted by (dy, dx): a turn moves every cell's peak sideways, forward motion moves the cells'
    peaks outwards, standing still keeps them at zero. Products of the two frames make this independent
    of edge polarity, which a stacked-frame CNN followed by average pooling has to learn first.
    """

    def __init__(self, max_shift: float = 0.125, steps: int = 4, regions: int = 3) -> None:
        super().__init__()
        self.max_shift, self.steps, self.regions = max_shift, steps, regions

    @property
    def out_dim(self) -> int:
        return (2 * self.steps + 1) * (self.steps + 1) * self.regions**2

    def forward(self, first: Tensor, second: Tensor) -> Tensor:
        """(N, 3, h, w) x 2 -> (N, out_dim)."""
        a, b = (local_contrast(grey(x)) for x in (first, second))
        h, w = a.shape[-2:]
        mx = max(1, round(self.max_shift * w))
        my = max(1, round(self.max_shift * h / 2))
        xs = torch.linspace(-mx, mx, 2 * self.steps + 1).round().long().tolist()
        ys = torch.linspace(-my, my, self.steps + 1).round().long().tolist()
        padded = F.pad(b, (mx, mx, my, my), mode="replicate")
        scores = [a * padded[..., my + dy : my + dy + h, mx + dx : mx + dx + w] for dy in ys for dx in xs]
        return F.adaptive_avg_pool2d(torch.cat(scores, dim=1), self.regions).flatten(1)


REGISTRATION_DIM = 64


class FlowEncoder(nn.Module):
    """Learned ego-motion encoder: a 6-channel CNN on stacked frame pairs, mean-pooled over time.

    A pair (I_k, I_k+1) is stacked along channels so that the first convolutions can compare the
    two frames pixel by pixel, which is what optical flow needs and a per-frame encoder cannot do.
    With `cost_volume`, the pair's regional correlation volume (`CostVolume`) goes through a small
    learned MLP and joins the CNN's features. With `registration`, one more pair, (live frame,
    reference frame at the robot's progress), has its own projection added to the embedding: how the
    live view is displaced from where the reference says the robot should be, which is what a
    closed-loop policy corrects drift with.
    """

    def __init__(self, channels: tuple[int, ...], out_dim: int, cost_volume: bool = True,
                 registration: bool = False) -> None:
        super().__init__()

        def conv(c_in: int, c_out: int, k: int, stride: int) -> nn.Sequential:
            return nn.Sequential(
                nn.Conv2d(c_in, c_out, k, stride=stride, padding=k // 2, bias=False),
                nn.GroupNorm(min(8, c_out), c_out),
                nn.SiLU(),
            )

        layers = [conv(6, channels[0], 7, 2)]
        for c_in, c_out in zip(channels[:-1], channels[1:], strict=True):
            layers += [conv(c_in, c_out, 3, 2), conv(c_out, c_out, 3, 1)]
        self.cnn = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.cost_volume = CostVolume() if cost_volume else None
        corr_dim = channels[-1] // 2 if cost_volume else 0
        if self.cost_volume is not None:
            self.corr = nn.Sequential(nn.Linear(self.cost_volume.out_dim, corr_dim), nn.SiLU())
        self.pair_dim = channels[-1] + corr_dim
        self.head = nn.Sequential(nn.Linear(self.pair_dim, self.pair_dim), nn.SiLU(), nn.Linear(self.pair_dim, out_dim))
        # A displacement needs few numbers (shift, scale, rotation): a narrow bottleneck keeps the paper's budget.
        self.registration = (
            nn.Sequential(nn.Linear(self.pair_dim, REGISTRATION_DIM), nn.SiLU(), nn.Linear(REGISTRATION_DIM, out_dim))
            if registration else None
        )

    def pair_features(self, first: Tensor, second: Tensor) -> Tensor:
        """(N, 3, h, w) x 2 -> (N, pair_dim) motion features of each pair (before temporal pooling)."""
        feats = self.cnn(torch.cat([first, second], dim=1))
        if self.cost_volume is None:
            return feats
        return torch.cat([feats, self.corr(self.cost_volume(first, second))], dim=1)

    def pool(self, pair_feats: Tensor, registration: Tensor | None = None) -> Tensor:
        """(B, P, pair_dim) -> (B, out_dim): temporal mean pooling then projection.

        `registration` (B, pair_dim) are the (live, reference) pair's features; required exactly when
        the encoder was built with `registration=True`.
        """
        out = self.head(pair_feats.mean(dim=1))
        if (registration is None) != (self.registration is None):
            raise ValueError("registration pair features must be given exactly when the encoder has a registration head")
        return out if registration is None else out + self.registration(registration)

    def forward(self, frames: Tensor, live: Tensor | None = None, now: int = 0) -> Tensor:
        """(B, K, 3, h, w) window [+ (B, 3, h, w) live frame] -> (B, out_dim) from its K-1 consecutive pairs.

        The registration pair is the live frame with the window's current frame `now`; without a live
        frame, that frame with itself (open loop: the robot is taken to be where the reference is).
        """
        b, k = frames.shape[:2]
        first = frames[:, :-1].reshape(b * (k - 1), *frames.shape[2:])
        second = frames[:, 1:].reshape(b * (k - 1), *frames.shape[2:])
        registration = None
        if self.registration is not None:
            registration = self.pair_features(frames[:, now] if live is None else live, frames[:, now])
        return self.pool(self.pair_features(first, second).view(b, k - 1, -1), registration)


class RunningStandardize(nn.Module):
    """Per-dimension standardisation of a frozen feature with running statistics kept as buffers.

    Frozen backbone features share a large common component across samples (a CLS token after the
    final LayerNorm), so the differences that carry information are small next to it. Subtracting
    the running mean and dividing by the running std gives every part of the condition unit spread.
    Statistics update only in training mode (EMA; the first batch initialises them) and are saved
    with the checkpoint, so training and inference normalise identically.
    """

    def __init__(self, dim: int, momentum: float = 0.01, eps: float = 1e-6) -> None:
        super().__init__()
        self.momentum = momentum
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("initialised", torch.zeros((), dtype=torch.bool))

    def forward(self, x: Tensor) -> Tensor:
        if self.training and x.shape[0] > 1:
            with torch.no_grad():
                flat = x.detach().reshape(-1, x.shape[-1]).float()
                mean, var = flat.mean(0), flat.var(0, unbiased=False)
                if not bool(self.initialised):
                    self.mean.copy_(mean)
                    self.var.copy_(var)
                    self.initialised.fill_(True)
                else:
                    self.mean.lerp_(mean, self.momentum)
                    self.var.lerp_(var, self.momentum)
        return (x - self.mean) / torch.sqrt(self.var + self.eps)


class ConditionNorm(nn.Module):
    """Brings the four parts of c to a common scale before they are concatenated.

    Frozen parts (goal vision, observation vision, language) are standardised with running statistics;
    the learned flow embedding gets a LayerNorm, since its statistics move while it trains.
    """

    def __init__(self, vision_dim: int, flow_dim: int, text_dim: int) -> None:
        super().__init__()
        self.goal_vision = RunningStandardize(vision_dim)
        self.flow = nn.LayerNorm(flow_dim)
        self.obs_vision = RunningStandardize(vision_dim)
        self.language = RunningStandardize(text_dim)

    def forward(self, goal_vision: Tensor, flow: Tensor, obs_vision: Tensor, language: Tensor) -> tuple[Tensor, ...]:
        return self.goal_vision(goal_vision), self.flow(flow), self.obs_vision(obs_vision), self.language(language)
