"""Embodiment limits and the motion-plan -> velocity-profile integration used by the geometric
generators and the judge's kinematic checks.

Limits come from the world's embodiment table, so Stage I, the dataset actions and the envs agree on
what a normalised command of 1.0 means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from stage1_agent.records import MotionPlan


@dataclass(frozen=True)
class Limits:
    name: str
    vx_max: float  # m/s
    vy_max: float  # m/s (lateral for g1, climb for the drone, unused for wheeled)
    omega_max: float  # rad/s
    accel_max: float  # m/s^2
    vy_mode: str  # lateral | none | climb
    camera_height: float  # m
    fovy_deg: float
    cruise: float  # fraction of vx_max a nominal clip walks/drives/flies at


CRUISE = {"g1": 0.6, "wheeled": 0.6, "drone": 0.5}  # fraction of vx_max a nominal clip moves at


def limits_for(embodiment: str) -> Limits:
    e = get_embodiment(embodiment)
    return Limits(e.name, e.vx_max, e.vy_max, e.omega_max, e.accel_max, e.vy_mode, e.camera_height, e.fovy_deg,
                  CRUISE[embodiment])


@dataclass(frozen=True)
class Trajectory:
    """Body-frame velocities per step and the integrated poses (x fwd, y left, z up, yaw) from the start."""

    velocities: np.ndarray  # (N, 4) vx, vy(lateral), omega, vz in physical units
    poses: np.ndarray  # (N+1, 4) x, y, z, yaw in the start frame
    commands: np.ndarray  # (N, 3) normalised (vx, vy, omega) in [-1, 1] (vy = climb for drones)
    fps: int


def _window(phase: str) -> tuple[float, float]:
    return {"start": (0.03, 0.4), "middle": (0.3, 0.7), "end": (0.55, 0.9), "throughout": (0.03, 0.88)}.get(phase, (0.3, 0.7))


def _smooth_box(t: np.ndarray, a: float, b: float, ramp: float) -> np.ndarray:
    """1 inside [a, b], cosine ramps of width `ramp` at both ends, 0 outside."""
    up = np.clip((t - a) / max(ramp, 1e-6), 0.0, 1.0)
    down = np.clip((b - t) / max(ramp, 1e-6), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * np.minimum(up, down))


def plan_trajectory(plan: MotionPlan, embodiment: str, fps: int, *, hold_s: float = 1.0) -> Trajectory:
    """Velocity profile that realises the plan: ramp up, cruise, ramp down, then rest (when `stop`)."""
    lim = limits_for(embodiment)
    speed = lim.vx_max * lim.cruise * max(plan.speed_scale, 0.05)
    travel = max(0.0, plan.distance_m - max(0.0, (plan.stop_distance_m or 0.5) - 0.5)) if plan.forward or plan.lateral else 0.0
    moving_s = travel / speed if travel > 0 else 0.0
    turn = np.deg2rad(plan.turn_deg)
    a, b = _window(plan.turn_phase if moving_s > 0 else "throughout")
    # The turn must fit within the yaw-rate limit at the nominal speed scale (faster plans turn faster).
    yaw_rate = lim.omega_max * 0.7 * max(plan.speed_scale, 0.05)
    turn_s = abs(turn) / yaw_rate / max(b - a, 0.1) if turn else 0.0
    active_s = float(np.clip(max(moving_s, turn_s, 1.5), 1.5, 14.0))
    total_s = active_s + (hold_s if plan.stop else 0.0)
    n = max(int(round(total_s * fps)), 8)
    t = (np.arange(n) + 0.5) / fps / active_s  # normalised time of each step's midpoint
    ramp = 0.12
    drive = _smooth_box(t, 0.0, 1.0, ramp) if plan.stop else np.clip(t / ramp, 0, 1)
    vel = np.zeros((n, 4))
    if travel > 0:
        norm = np.hypot(plan.forward, plan.lateral) or 1.0
        mean_drive = drive[t <= 1.0].mean() if np.any(t <= 1.0) else 1.0
        v = speed * drive / max(mean_drive, 1e-6) * (moving_s / active_s)
        vel[:, 0] = v * plan.forward / norm
        vel[:, 1] = v * plan.lateral / norm
    if turn:
        w = _smooth_box(t, a, b, 0.08)
        area = w.sum() / fps
        vel[:, 2] = turn * w / max(area, 1e-6)
    if plan.climb_m:
        w = _smooth_box(t, 0.05, 0.85, 0.1)
        vel[:, 3] = plan.climb_m * w / max(w.sum() / fps, 1e-6)
    poses = np.zeros((n + 1, 4))
    dt = 1.0 / fps
    for i in range(n):
        x, y, z, yaw = poses[i]
        mid = yaw + 0.5 * vel[i, 2] * dt
        poses[i + 1] = (
            x + (vel[i, 0] * np.cos(mid) - vel[i, 1] * np.sin(mid)) * dt,
            y + (vel[i, 0] * np.sin(mid) + vel[i, 1] * np.cos(mid)) * dt,
            z + vel[i, 3] * dt,
            yaw + vel[i, 2] * dt,
        )
    second = vel[:, 3] / lim.vy_max if lim.vy_mode == "climb" else (vel[:, 1] / lim.vy_max if lim.vy_max > 0 else 0 * vel[:, 1])
    commands = np.stack([vel[:, 0] / lim.vx_max, second, vel[:, 2] / lim.omega_max], axis=1)
    return Trajectory(vel, poses, np.clip(commands, -1.0, 1.0).astype(np.float32), fps)
