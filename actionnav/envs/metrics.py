"""Episode metrics against the expert: SR, ATE, DA, SPL, nDTW; and their aggregation.

Definitions (also in docs/simulation.md):
- ATE (m): RMSE of time-matched planar positions, robot at step t vs the expert rehearsal at step t
  (TUM RGB-D absolute trajectory error without the alignment step: both start at the same known pose).
  The shorter trajectory is padded with its last position, so stopping early or late costs error.
- DA (%): share of the robot's steps whose commanded motion agrees with the expert's command at the same
  step (the expert's commands are padded with "stop" after it finished). Moving steps (commanded planar
  speed >= MOVE_EPS of the limit on either side) agree when both move and their world-frame planar
  directions differ by at most DA_TOLERANCE_DEG; steps where both are planar-stationary agree when
  their yaw-rate commands agree in sign (both turning the same way, or both still).
- SPL: success * L_ref / max(L_robot, L_ref), L_ref = expert path length (turning tasks: success).
- nDTW: exp(-DTW(robot, expert) / (len(expert) * goal_radius)), planar positions per step.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any

import numpy as np

from actionnav.envs.embodiments import Embodiment

DA_TOLERANCE_DEG = 30.0
MOVE_EPS = 0.05  # normalised planar command below which a step counts as stationary
TURN_EPS = 0.05  # normalised yaw-rate command below which a step counts as not turning


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    if len(a) >= n:
        return a[:n]
    return np.concatenate([a, np.repeat(a[-1:], n - len(a), axis=0)])


def ate(positions: np.ndarray, reference: np.ndarray) -> float:
    """RMSE (m) between time-matched planar positions (T, 2+) and (T_ref, 2+), no alignment."""
    n = max(len(positions), len(reference))
    p, r = _pad(np.asarray(positions)[:, :2], n), _pad(np.asarray(reference)[:, :2], n)
    return float(np.sqrt(np.mean(np.sum((p - r) ** 2, axis=1))))


def planar_world_motion(commands: np.ndarray, yaws: np.ndarray, emb: Embodiment) -> np.ndarray:
    """(T, 2) world-frame planar motion commanded by normalised commands at headings `yaws`."""
    c = np.clip(np.nan_to_num(np.asarray(commands, dtype=np.float64)), -1.0, 1.0)
    fwd = c[:, 0] * emb.vx_max
    lat = c[:, 1] * emb.vy_max if emb.vy_mode == "lateral" else np.zeros(len(c))
    cy, sy = np.cos(yaws), np.sin(yaws)
    return np.stack([cy * fwd - sy * lat, sy * fwd + cy * lat], axis=1)


def direction_accuracy(commands: np.ndarray, poses: np.ndarray, ref_commands: np.ndarray, ref_poses: np.ndarray,
                       emb: Embodiment, tolerance_deg: float = DA_TOLERANCE_DEG) -> float:
    """Fraction (0..1) of the robot's steps whose commanded motion agrees with the expert's."""
    commands = np.asarray(commands, dtype=np.float64).reshape(-1, 3)
    n = len(commands)
    if n == 0:
        return float("nan")
    ref_commands = np.asarray(ref_commands, dtype=np.float64).reshape(-1, 3)
    ref = np.zeros((n, 3))
    m = min(n, len(ref_commands))
    ref[:m] = ref_commands[:m]  # after the expert finished it commands "stop"
    yaw = np.asarray(poses)[:n, 3]
    ref_yaw = _pad(np.asarray(ref_poses)[:, 3:4], n)[:, 0]
    scale = max(emb.vx_max, emb.vy_max if emb.vy_mode == "lateral" else 0.0)
    mv = planar_world_motion(commands, yaw, emb) / scale
    mr = planar_world_motion(ref, ref_yaw, emb) / scale
    sv, sr = np.linalg.norm(mv, axis=1), np.linalg.norm(mr, axis=1)
    move_v, move_r = sv >= MOVE_EPS, sr >= MOVE_EPS
    cosang = np.sum(mv * mr, axis=1) / np.maximum(sv * sr, 1e-12)
    agree_move = move_v & move_r & (cosang >= math.cos(math.radians(tolerance_deg)))
    turn_v = np.where(np.abs(commands[:, 2]) >= TURN_EPS, np.sign(commands[:, 2]), 0.0)
    turn_r = np.where(np.abs(ref[:, 2]) >= TURN_EPS, np.sign(ref[:, 2]), 0.0)
    agree_still = ~move_v & ~move_r & (turn_v == turn_r)
    return float(np.mean(agree_move | agree_still))


def path_length(positions: np.ndarray) -> float:
    p = np.asarray(positions)[:, :2]
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0


def spl(success: bool, positions: np.ndarray, ref_length: float) -> float:
    if not success:
        return 0.0
    if ref_length < 0.1:  # turning in place: no path to be efficient about
        return 1.0
    return float(ref_length / max(path_length(positions), ref_length))


def ndtw(positions: np.ndarray, reference: np.ndarray, threshold: float) -> float:
    """Normalised dynamic time warping (Ilharco et al. 2019) of planar positions."""
    p, r = np.asarray(positions)[:, :2], np.asarray(reference)[:, :2]
    cost = np.linalg.norm(p[:, None, :] - r[None, :, :], axis=2)  # (T, T_ref)
    acc = np.full((len(p) + 1, len(r) + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, len(p) + 1):  # row-wise recurrence; inner min vectorised via cumulative pass
        row_diag = np.minimum(acc[i - 1, :-1], acc[i - 1, 1:])  # from (i-1, j-1) or (i-1, j)
        cur = np.empty(len(r) + 1)
        cur[0] = np.inf
        best = np.inf
        for j in range(1, len(r) + 1):
            best = cost[i - 1, j - 1] + min(row_diag[j - 1], best)
            cur[j] = best
        acc[i] = cur
    return float(np.exp(-acc[-1, -1] / (len(r) * max(threshold, 1e-6))))


def episode_metrics(*, success: bool, collided: bool, poses: np.ndarray, commands: np.ndarray,
                    ref_poses: np.ndarray, ref_commands: np.ndarray, ref_length: float, goal_radius: float,
                    emb: Embodiment) -> dict[str, float]:
    """All per-episode numbers for one rollout vs the expert rehearsal of the same task."""
    return {
        "success": float(success),
        "collided": float(collided),
        "ate": ate(poses, ref_poses),
        "da": direction_accuracy(commands, poses, ref_commands, ref_poses, emb),
        "spl": spl(success, poses, ref_length),
        "ndtw": ndtw(poses, ref_poses, goal_radius),
        "path_length": path_length(poses),
        "steps": float(len(commands)),
    }


def aggregate(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Group episode records by embodiment and suite: SR (%), ATE (m), DA (%), SPL, nDTW, n."""
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        groups[f"{r['embodiment']}/{r['suite']}"].append(r)
        groups[f"{r['embodiment']}/all"].append(r)

    def summary(rs: list[dict[str, Any]]) -> dict[str, float]:
        mean = lambda k: float(np.nanmean([r[k] for r in rs]))  # noqa: E731
        return {"n_episodes": len(rs), "SR": 100.0 * mean("success"), "ATE_m": mean("ate"), "DA": 100.0 * mean("da"),
                "SPL": mean("spl"), "nDTW": mean("ndtw"), "collision_rate": 100.0 * mean("collided"),
                # control steps where the policy's command was not finite and the robot was stopped instead
                "nonfinite_stops": int(sum(r.get("nonfinite_stops", 0) for r in rs))}

    return {k: summary(v) for k, v in sorted(groups.items())}
