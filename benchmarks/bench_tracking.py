"""Progress-tracking benchmark: how well closed loop knows where along the reference the robot is.

    python benchmarks/bench_tracking.py [--tasks 12] [--vision-backbone PATH_OR_NAME]

For G1 validation tasks, the reference is the expert's clean rehearsal and the "live" run is the same
task driven (a) on pace, (b) by a slower expert (speed_scale 0.7: the reference over-states the pace,
as a Stage I clip with a scale mismatch does), (c) with drift pushes (the perturbed demonstrations).
The true progress of every live frame is the nearest reference pose (`align_progress`). Each tracker
(`track_progress` on DINOv2 features or on thumbnails, and the clock) is scored by its mean absolute
error in frames, the share of steps within 3 frames, and the error at the run's last frame (where
arrival is decided). Without --vision-backbone the DINOv2 is the demo's small random one.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch
from transformers import AutoModel

from actionnav.datasets.sim_episodes import _perturbations, align_progress
from lerobot_flowdit.encoders import prepare_frames, thumbnail_descriptor
from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.expert import ExpertParams, run_expert
from actionnav.envs.rehearsal import render_route
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import make_task_suite
from lerobot_flowdit.modeling_flowdit import track_progress
from lerobot_flowdit.tiny_backbones import save_tiny_backbones


def _runs(task, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Clean reference frames, and per condition (live frames, true reference index per live frame)."""
    sim = NavSim(task.scene(), get_embodiment(task.embodiment), task.start_pose)
    try:
        clean = render_route(task, run_expert(task, sim=sim).commands, sim=sim)
        out = {"on pace": (clean.frames, np.arange(len(clean.frames)))}
        slow = render_route(task, run_expert(task, ExpertParams(speed_scale=0.7), sim=sim).commands, sim=sim)
        out["slower (0.7x)"] = (slow.frames, align_progress(slow.poses, clean.poses))
        pushes = _perturbations(task, len(clean.frames) - 1, rng)
        drift = run_expert(task, ExpertParams(), pushes, sim=sim)
        pushed = render_route(task, drift.commands, sim=sim)
        out["drift pushes"] = (pushed.frames, align_progress(pushed.poses, clean.poses))
        return clean.frames, out
    finally:
        sim.close()


def _track(ref: torch.Tensor, live: torch.Tensor, search: int, prior: float) -> np.ndarray:
    """Positions the tracker reports for each live step (step 0 starts at 0, as the policy does)."""
    pos = torch.zeros(1, dtype=torch.long)
    length = torch.tensor([ref.shape[0]])
    out = [0]
    for t in range(1, live.shape[0]):
        pos = track_progress(pos, ref[None], live[t][None], length, search, prior)
        out.append(int(pos))
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", type=int, default=12, help="G1 val tasks (spread over the categories)")
    ap.add_argument("--vision-backbone", default=None, help="DINOv2 name or folder (default: small random one)")
    ap.add_argument("--search", type=int, default=6)
    ap.add_argument("--prior", type=float, default=0.02)
    a = ap.parse_args()
    torch.set_grad_enabled(False)
    with tempfile.TemporaryDirectory() as tmp:
        vision_name = a.vision_backbone or str(save_tiny_backbones(Path(tmp))[0])
        vision = AutoModel.from_pretrained(vision_name).eval()
        suite = make_task_suite("g1", "val")
        tasks = [suite[i] for i in np.linspace(0, len(suite) - 1, a.tasks).round().astype(int)]
        rng = np.random.default_rng(0)
        episodes = []
        for task in tasks:
            ref, runs = _runs(task, rng)
            episodes.append((ref, runs))

        def descriptors(frames: np.ndarray) -> dict[str, torch.Tensor]:
            x = prepare_frames(torch.from_numpy(frames), 224)
            out = vision(pixel_values=x)
            return {"dinov2": out.pooler_output.float(), "thumbnail": thumbnail_descriptor(x)}

        encoded = [(descriptors(ref), {k: (descriptors(f), idx) for k, (f, idx) in runs.items()})
                   for ref, runs in episodes]
        # The policy standardises DINOv2 features with training statistics; these frames' own stand in.
        allv = torch.cat([r["dinov2"] for r, _ in encoded])
        mean, std = allv.mean(0), allv.std(0) + 1e-6
        rows: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
        for ref, runs in encoded:
            n_ref = ref["dinov2"].shape[0]
            for cond, (live, truth) in runs.items():
                trackers = {
                    "clock": np.minimum(np.arange(len(truth)), n_ref - 1),
                    "dinov2": _track((ref["dinov2"] - mean) / std, (live["dinov2"] - mean) / std, a.search, a.prior),
                    "thumbnail": _track(ref["thumbnail"], live["thumbnail"], a.search, a.prior),
                }
                for name, est in trackers.items():
                    err = np.abs(est - truth)
                    rows.setdefault((cond, name), []).append((err.mean(), (err <= 3).mean(), err[-1]))
    print(f"\nProgress tracking on {len(tasks)} G1 val tasks (errors in reference frames, 10 Hz)\n")
    print("| run | tracker | mean abs error | within 3 frames (%) | error at the last frame |")
    print("|---|---|---|---|---|")
    for (cond, name), vals in rows.items():
        v = np.array(vals)
        print(f"| {cond} | {name} | {v[:, 0].mean():.1f} | {100 * v[:, 1].mean():.0f} | {v[:, 2].mean():.1f} |")


if __name__ == "__main__":
    main()
