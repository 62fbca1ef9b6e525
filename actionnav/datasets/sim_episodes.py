"""Simulated demonstration episodes: the expert's clean rehearsal, or a perturbed run with corrective labels.

In a perturbed episode drift (a heading or sideways push) is added to the executed command for a few
steps; the recorded action is always the expert's own decision at the state the robot is really in,
so a policy learns how to get back on track. The reference frame of each step is the clean rehearsal's
frame at the progress index nearest to the robot's actual pose (monotone along the rehearsal). With a
reference gap (`EpisodePlan.gap`), that rehearsal is driven and rendered under the gap (another look,
start or camera) while the live episode stays in the world as it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.expert import ExpertParams, Perturbation, run_expert
from actionnav.envs.reference_gap import ReferenceGap, render_reference
from actionnav.envs.rehearsal import render_route
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import NavTask
from actionnav.geometry import wrap_angle

HEADING_WEIGHT = 0.5  # metres of position error per radian of heading error when matching progress


@dataclass(frozen=True)
class EpisodePlan:
    """What one dataset episode will be (decided up front so a resumed build makes the same data)."""

    index: int
    task: NavTask
    split: str
    perturb: bool
    seed: int
    gap: ReferenceGap = field(default_factory=ReferenceGap)  # how the reference differs from the live world


@dataclass
class EpisodeData:
    """Per-step arrays of one episode (N steps)."""

    live: np.ndarray  # (N, H, W, 3) uint8
    reference: np.ndarray  # (N, H, W, 3) uint8
    state: np.ndarray  # (N, 4) float32
    action: np.ndarray  # (N, 3) float32, normalised
    perturbed: bool
    success: bool

    @property
    def length(self) -> int:
        return len(self.action)


def align_progress(poses: np.ndarray, ref_poses: np.ndarray, window: int = 30) -> np.ndarray:
    """(N,) index into `ref_poses` nearest to each pose, never moving backwards along the reference."""
    idx = np.zeros(len(poses), dtype=np.int64)
    k = 0
    for t, p in enumerate(poses):
        hi = min(len(ref_poses), k + window + 1)
        cand = ref_poses[k:hi]
        d = np.linalg.norm(cand[:, :2] - p[None, :2], axis=1)
        d = d + HEADING_WEIGHT * np.abs(np.vectorize(wrap_angle)(cand[:, 3] - p[3]))
        if cand.shape[1] > 2:
            d = d + np.abs(cand[:, 2] - p[2])
        k = k + int(np.argmin(d))
        idx[t] = k
    return idx


def _perturbations(task: NavTask, n_clean: int, rng: np.random.Generator) -> tuple[Perturbation, ...]:
    """One or two drift windows inside the moving part of the episode."""
    emb = get_embodiment(task.embodiment)
    out = []
    for _ in range(int(rng.integers(1, 3))):
        start = int(rng.uniform(0.1, 0.6) * n_clean)
        duration = int(rng.integers(4, 10))
        sign = float(rng.choice([-1.0, 1.0]))
        if emb.vy_mode == "lateral" and rng.random() < 0.5:
            offset = (0.0, sign * float(rng.uniform(0.3, 0.6)), 0.0)  # sideways push
        else:
            offset = (0.0, 0.0, sign * float(rng.uniform(0.25, 0.5)))  # heading drift
        out.append(Perturbation(start, duration, offset))
    return tuple(out)


def simulate_episode(plan: EpisodePlan, attempts: int = 3) -> EpisodeData:
    """Physics + rendering for one planned episode."""
    task = plan.task
    emb = get_embodiment(task.embodiment)
    sim = NavSim(task.scene(), emb, task.start_pose)
    try:
        clean = run_expert(task, ExpertParams(), sim=sim)
        clean_render = render_route(task, clean.commands, sim=sim)
        n = len(clean.commands)
        ref_frames, ref_poses = clean_render.frames, clean_render.poses
        if not plan.gap.is_identity:
            gapped = render_reference(task, plan.gap, sim.image_size)
            ref_frames, ref_poses = gapped.frames, gapped.poses
        if plan.perturb:
            rng = np.random.default_rng([plan.seed, plan.index])
            for _ in range(attempts):
                run = run_expert(task, ExpertParams(), _perturbations(task, n, rng), sim=sim)
                if run.success and not run.collided and run.perturbed_steps.any():
                    live = render_route(task, run.commands, sim=sim)
                    m = len(run.commands)
                    idx = align_progress(run.poses[:m], ref_poses)
                    return EpisodeData(
                        live=live.frames[:m], reference=ref_frames[idx], state=run.poses[:m].astype(np.float32),
                        action=run.labels.astype(np.float32), perturbed=True, success=True,
                    )
        reference = clean_render.frames[:n] if plan.gap.is_identity else ref_frames[align_progress(clean.poses[:n], ref_poses)]
        return EpisodeData(
            live=clean_render.frames[:n], reference=reference, state=clean.poses[:n].astype(np.float32),
            action=clean.commands.astype(np.float32), perturbed=False, success=clean.success,
        )
    finally:
        sim.close()
