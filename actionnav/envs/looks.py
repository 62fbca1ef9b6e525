"""Scene looks: other textures, colours and lights for the same room, to render a reference unlike the world.

A video model's reference differs from the world the robot sees in every surface, colour and light. A
`Look` rewrites a compiled scene's appearance in place (texture texels, material and paint colours,
lights, the headlight) before its first render, and grades the rendered frames (white balance, gamma,
softness), leaving geometry and physics alone. Looks come in two disjoint sets: `train` (reference-gap
augmentation in the datasets) and `eval` (the env's `appearance` gap). They draw their hues from
interleaved 30-degree bins and their textures from separate seed ranges, so no training episode shows
a look of the evaluation set.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from actionnav.envs.textures import value_noise

LOOK_SETS = ("train", "eval")
HUE_BIN_DEG = 30.0
_SALT = {"train": 7_101, "eval": 9_203}


@dataclass(frozen=True)
class Look:
    """One member of a look set (`index` picks it; the same index always gives the same look)."""

    index: int
    set: str = "eval"

    def __post_init__(self) -> None:
        if self.set not in LOOK_SETS:
            raise ValueError(f"look set {self.set!r}: choose one of {LOOK_SETS}")
        if self.index < 0:
            raise ValueError(f"look index must be >= 0, got {self.index}")

    def rng(self) -> np.random.Generator:
        return np.random.default_rng([_SALT[self.set], self.index])

    def hue_deg(self, rng: np.random.Generator) -> float:
        """A hue in one of this set's bins (train: even bins, eval: odd ones)."""
        parity = 0 if self.set == "train" else 1
        k = 2 * int(rng.integers(0, int(360 / HUE_BIN_DEG) // 2)) + parity
        return float((k + rng.uniform(0.1, 0.9)) * HUE_BIN_DEG)

    def grade(self) -> tuple[np.ndarray, float, float]:
        """(per-channel gain (3,), gamma, blur sigma in px) applied to every rendered frame."""
        rng = np.random.default_rng([_SALT[self.set], self.index, 1])
        return rng.uniform(0.85, 1.15, 3), float(rng.uniform(0.8, 1.25)), float(rng.uniform(0.0, 1.0))


def _tint(hue_deg: float, saturation: float) -> np.ndarray:
    """(3,) RGB multiplier in (0, 1] of this hue and saturation at full value."""
    hsv = np.array([[[hue_deg / 2.0, saturation * 255.0, 255.0]]], dtype=np.float32)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0].astype(np.float64) / 255.0


def _shift_hue(rgb: np.ndarray, degrees: float, sat_gain: float, val_gain: float) -> np.ndarray:
    """(N, 3) RGB in [0, 1] with the hue rotated and saturation / value scaled."""
    img = (np.clip(rgb, 0, 1) * 255).astype(np.uint8)[None]
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV_FULL).astype(np.float64)
    hsv[..., 0] = (hsv[..., 0] + degrees * 256.0 / 360.0) % 256.0
    hsv[..., 1] = np.clip(hsv[..., 1] * sat_gain, 0, 255)
    hsv[..., 2] = np.clip(hsv[..., 2] * val_gain, 0, 255)
    out = cv2.cvtColor(hsv.round().astype(np.uint8), cv2.COLOR_HSV2RGB_FULL)
    return out[0].astype(np.float64) / 255.0


def apply_look(model, look: Look) -> None:
    """Rewrite `model`'s (a `mujoco.MjModel`) textures, colours and lights as `look`, in place.

    Call it before the first render: a renderer uploads the textures when it is made."""
    rng = look.rng()
    for t in range(model.ntex):  # every texture: new noise at other scales, tinted
        w, h, nc, adr = int(model.tex_width[t]), int(model.tex_height[t]), int(model.tex_nchannel[t]), int(model.tex_adr[t])
        if w != h or nc < 3:
            continue
        octaves = int(rng.integers(2, 5))
        cells = tuple(sorted(int(c) for c in rng.integers(3, max(4, w // 2), octaves)))
        weights = tuple(float(x) for x in rng.uniform(0.3, 1.0, octaves))
        darkest = float(rng.uniform(0.4, 0.8))
        grey = darkest + (1 - darkest) * value_noise(w, cells, weights, int(rng.integers(1 << 30)))
        tint = 1.0 - float(rng.uniform(0.0, 0.3)) * (1.0 - _tint(look.hue_deg(rng), 1.0))
        texels = (grey[..., None] * tint[None, None] * 255).round().clip(0, 255).astype(np.uint8)
        block = model.tex_data[adr:adr + w * h * nc].reshape(h, w, nc)
        block[..., :3] = texels
    for m in range(model.nmat):  # surfaces: a new colour of moderate saturation, brightness kept near
        rgba = model.mat_rgba[m]
        if rgba[3] <= 0:
            continue
        tint = _tint(look.hue_deg(rng), float(rng.uniform(0.1, 0.45)))
        rgba[:3] = np.clip(rgba[:3].mean() * tint * rng.uniform(0.85, 1.2) / max(tint.mean(), 1e-6), 0.05, 1.0)
    painted = (model.geom_matid < 0) & (model.geom_rgba[:, 3] > 0)
    if painted.any():  # paint keeps its colour name: a small hue turn, other saturation and value
        rgb = model.geom_rgba[painted, :3]
        model.geom_rgba[painted, :3] = _shift_hue(rgb, float(rng.uniform(-12, 12)), float(rng.uniform(0.75, 1.15)),
                                                  float(rng.uniform(0.8, 1.15)))
    warm = _tint(look.hue_deg(rng), float(rng.uniform(0.0, 0.3)))
    for i in range(model.nlight):
        model.light_diffuse[i] = np.clip(model.light_diffuse[i] * rng.uniform(0.6, 1.5) * warm / max(warm.mean(), 1e-6), 0, 1)
        model.light_pos[i, :2] += rng.uniform(-1.5, 1.5, 2)
    model.vis.headlight.ambient[:] = np.clip(model.vis.headlight.ambient * rng.uniform(0.6, 1.4), 0, 1)
    model.vis.headlight.diffuse[:] = np.clip(model.vis.headlight.diffuse * rng.uniform(0.6, 1.4), 0, 1)


def grade_frames(frames: np.ndarray, look: Look) -> np.ndarray:
    """(..., H, W, 3) uint8 frames with the look's white balance, gamma and softness."""
    gain, gamma, sigma = look.grade()
    x = np.asarray(frames, dtype=np.float32) / 255.0
    x = np.clip(x * gain.astype(np.float32), 0, 1) ** np.float32(gamma)
    out = (x * 255).round().astype(np.uint8)
    if sigma > 0.2:
        flat = out.reshape(-1, *out.shape[-3:])
        out = np.stack([cv2.GaussianBlur(f, (0, 0), sigma) for f in flat]).reshape(out.shape)
    return out
