"""Offline ego-motion "generator" for real photos: re-projects the first image through a moving camera.

This is a geometric approximation, not a generative model. Each output pixel's ray is intersected
with a box-shaped room prior (floor at the camera height, ceiling, side walls, end wall) to get a
depth, and the point is projected back into the first image. Because depth varies across the image
(near floor vs. far wall) forward or sideways motion produces real motion parallax, unlike a zoom;
pure rotation produces none, as it should. Regions never seen in I_0 (beyond the field of view
during a turn) are filled by wrapping the image cylindrically, which keeps the flow consistent but
is visibly a seam. It is steered only by the prompt's motion plan (the wording is ignored).
"""

from __future__ import annotations

import cv2
import numpy as np

from actionnav.schema import FPS
from stage1_agent.kinematics import limits_for, plan_trajectory
from stage1_agent.records import Prompt, Task, Video

ROOM = {"half_width": 3.0, "ceiling": 2.8, "ahead": 12.0, "behind": 6.0}


def _resize_for_generation(image: np.ndarray, max_side: int) -> np.ndarray:
    h, w = image.shape[:2]
    scale = min(1.0, max_side / max(h, w))
    nh, nw = max(2, int(round(h * scale / 2)) * 2), max(2, int(round(w * scale / 2)) * 2)
    return cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA) if (nh, nw) != (h, w) else image


def _ray_room_depth(origin: np.ndarray, dirs: np.ndarray, ceiling: float) -> np.ndarray:
    """Distance along each (unit) ray to the first wall/floor/ceiling of the room prior."""
    t = np.full(dirs.shape[:-1], np.inf)
    planes = (
        (2, 0.0), (2, ceiling),
        (1, ROOM["half_width"]), (1, -ROOM["half_width"]),
        (0, ROOM["ahead"]), (0, -ROOM["behind"]),
    )
    for axis, value in planes:
        d = dirs[..., axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            ti = (value - origin[axis]) / d
        ti = np.where((ti > 1e-3) & np.isfinite(ti), ti, np.inf)
        t = np.minimum(t, ti)
    return np.where(np.isfinite(t), t, ROOM["ahead"])


class EgoMotionGenerator:
    """Forward / turning / sideways / climbing ego-motion synthesised from one photo by perspective warping."""

    name = "egomotion"

    def __init__(self, fps: int | None = None, max_side: int = 256) -> None:
        self.fps = fps or FPS
        self.max_side = max_side

    def supports(self, task: Task) -> bool:
        return task.image is not None

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video:
        if task.image is None:
            raise ValueError("egomotion needs the first image I_0")
        image = _resize_for_generation(task.image, self.max_side)
        h, w = image.shape[:2]
        lim = limits_for(task.embodiment)
        plan = prompt.motion
        traj = plan_trajectory(plan, task.embodiment, self.fps)
        cam_h = lim.camera_height
        ceiling = max(ROOM["ceiling"], cam_h + 1.0 + max(plan.climb_m, 0.0))
        f = (h / 2) / np.tan(np.deg2rad(lim.fovy_deg) / 2)
        cx, cy = (w - 1) / 2, (h - 1) / 2
        alpha = np.arctan(cx / f)  # half horizontal field of view
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        # Camera rays in body axes (forward, left, up) before yaw.
        ray = np.stack([np.ones_like(u), -(u - cx) / f, -(v - cy) / f], axis=-1)
        ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
        rng = np.random.default_rng(seed)
        jitter = {"steady": 0.0, "smooth": 0.15, "handheld": 0.8}.get(plan.camera, 0.0)
        walked = 0.0
        frames = []
        margin = 0.4
        for i, (x, y, z, yaw) in enumerate(traj.poses):
            if i > 0:
                walked += float(np.hypot(*(traj.poses[i, :2] - traj.poses[i - 1, :2])))
            bob = sway = 0.0
            if task.embodiment == "g1" and walked > 0:
                phase = 2 * np.pi * walked / 0.45
                bob, sway = 0.012 * np.sin(2 * phase), 0.015 * np.sin(phase)
            yaw_j = yaw + np.deg2rad(jitter) * rng.standard_normal() if jitter else yaw
            pitch_j = np.deg2rad(jitter) * rng.standard_normal() if jitter else 0.0
            c, s = np.cos(yaw_j), np.sin(yaw_j)
            # Pitch about the body's left axis, then yaw about up.
            fwd = ray[..., 0] * np.cos(pitch_j) - ray[..., 2] * np.sin(pitch_j)
            up = ray[..., 0] * np.sin(pitch_j) + ray[..., 2] * np.cos(pitch_j)
            dirs = np.stack([fwd * c - ray[..., 1] * s, fwd * s + ray[..., 1] * c, up], axis=-1)
            origin = np.array([
                np.clip(x - sway * s, -ROOM["behind"] + margin, ROOM["ahead"] - margin),
                np.clip(y + sway * c, -ROOM["half_width"] + margin, ROOM["half_width"] - margin),
                np.clip(cam_h + z + bob, 0.15, ceiling - 0.15),
            ])
            depth = _ray_room_depth(origin, dirs, ceiling)
            p = origin + dirs * depth[..., None] - np.array([0.0, 0.0, cam_h])
            theta = np.arctan2(-p[..., 1], p[..., 0])
            r = np.hypot(p[..., 0], p[..., 1])
            wrapped = np.mod(theta + alpha, 2 * alpha) - alpha
            map_x = cx + f * np.tan(wrapped)
            map_y = cy - f * p[..., 2] / np.maximum(r * np.cos(wrapped), 1e-3)
            frame = cv2.remap(image, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REFLECT)
            frames.append(frame)
        return Video(
            frames=np.stack(frames).astype(np.uint8),
            fps=self.fps,
            generator=self.name,
            info={"kind": "geometric_warp", "poses": traj.poses.tolist(),
                  "max_speed_fraction": float(np.max(np.abs(traj.velocities[:, 0])) / lim.vx_max) if len(traj.velocities) else 0.0},
            commands=traj.commands,
        )
