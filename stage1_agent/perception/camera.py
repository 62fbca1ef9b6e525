"""The robot's own camera model, and depth lifted into its start frame: what Stage I may know of its body."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from actionnav.envs.embodiments import get_embodiment


@dataclass(frozen=True)
class Camera:
    """Pinhole camera of an embodiment: what Stage I may know about its own robot."""

    fovy_deg: float
    height_m: float
    pitch_deg: float  # negative looks down

    def focal_px(self, size: int) -> float:
        return (size / 2.0) / math.tan(math.radians(self.fovy_deg) / 2.0)


def camera_for(embodiment: str, height_m: float | None = None) -> Camera:
    """The embodiment's camera from the world's embodiment table."""
    e = get_embodiment(embodiment)
    h = height_m if height_m is not None else e.camera_height
    return Camera(float(e.fovy_deg), float(h), float(e.camera_pitch_deg))




def lift(depth: np.ndarray, camera: Camera) -> np.ndarray:
    """(H, W) depth along the view axis (m) -> (H, W, 3) points in the robot's frame at the camera's foot:
    x forward, y left, z up from the floor. Needs only the camera model (field of view, mount height and
    pitch), never where the robot is in the world. Pixels with no depth come out NaN."""
    h, w = depth.shape
    f = camera.focal_px(h)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float64)
    right, up = (u - w / 2.0) / f * d, -(v - h / 2.0) / f * d
    p = math.radians(camera.pitch_deg)
    fwd = d * math.cos(p) - up * math.sin(p)
    height = camera.height_m + d * math.sin(p) + up * math.cos(p)
    return np.stack([fwd, -right, height], axis=-1)
