"""A RECON-layout corpus simulated here: wheeled exploration runs written as RECON HDF5 files.

    python -m actionnav.datasets.sim_recon --out data/sim_recon_hdf5 --episodes 500 [--workers 2]
    python -m actionnav.datasets.convert_recon --src data/sim_recon_hdf5 --out data/sim_recon --workers 2

The paper pretrains on RECON (a Clearpath Jackal outdoors). Without the release, this makes a corpus of
the same kind and layout: another embodiment (the `wheeled` base), in scene seeds that no task split
uses (from CORPUS_SEED_BASE on), driving exploration routes (a chain of legs between random free points,
not the task suites' instructions). Each run is one HDF5 file with the fields `docs/datasets.md` lists
for the release: `images/rgb_left` (JPEG bytes), `jackal/position`, `jackal/yaw`,
`commands/linear_velocity`, `commands/angular_velocity`, `collision/any`, sampled at RECON's 3 Hz and
without timestamps, so `convert_recon` reads it exactly as it reads the real files.

Each file is written to a temporary name and renamed when complete, so a killed run leaves no partial
file; a rerun skips the files that exist and makes the same ones (every run is fixed by its index).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing
import os
import resource
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np
from tqdm import tqdm

from actionnav.datasets.convert_recon import (
    CMD_ANGULAR, CMD_LINEAR, COLLISION, DEFAULT_SOURCE_RATE, IMAGES, POSITION, YAW,
)
from actionnav.envs.embodiments import WHEELED, get_embodiment
from actionnav.envs.expert import run_expert
from actionnav.envs.planning import build_grid
from actionnav.envs.rehearsal import render_route
from actionnav.envs.scenes import generate_scene, scene_kind_for_seed
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import GOAL_RADIUS, PLANNER_CLEARANCE, SPLITS, NavGoal, NavTask
from actionnav.schema import FPS

CORPUS_SEED_BASE = 5_000_000  # above every task split's scene seeds (train 0, val 1M, test 2M, + offsets)
LEG_MIN_M, LEG_MAX_M = 2.0, 6.0
LEG_STEPS = 300
JPEG_QUALITY = 90


@dataclass(frozen=True)
class CorpusRun:
    index: int
    legs: int = 3
    rate_hz: float = DEFAULT_SOURCE_RATE
    image_size: int = 224
    embodiment: str = WHEELED

    @property
    def seed(self) -> int:
        return CORPUS_SEED_BASE + self.index


def file_name(index: int) -> str:
    return f"sim_recon_{index:06d}.hdf5"


def _leg_goal(grid, start: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    ok = grid.free & (grid.clearance > grid.inflate + 0.2)
    ii, jj = np.nonzero(ok)
    pts = np.stack([grid.origin[0] + jj * grid.resolution, grid.origin[1] + ii * grid.resolution], axis=1)
    d = np.linalg.norm(pts - start[None], axis=1)
    pts = pts[(d >= LEG_MIN_M) & (d <= LEG_MAX_M)]
    return pts[int(rng.integers(len(pts)))] if len(pts) else None


def simulate_run(run: CorpusRun) -> dict[str, np.ndarray]:
    """One exploration run at the sim's rate: frames (N+1, S, S, 3), poses (N+1, 4), physical commands (N, 3)."""
    emb = get_embodiment(run.embodiment)
    kind = scene_kind_for_seed(run.seed)
    scene = generate_scene(kind, run.seed)
    grid = build_grid(scene, emb.radius + PLANNER_CLEARANCE)
    rng = np.random.default_rng([run.seed, 11])
    free = np.argwhere(grid.clearance > grid.inflate + 0.3)
    if len(free) == 0:
        raise ValueError(f"scene seed {run.seed} has no free start")
    i, j = free[int(rng.integers(len(free)))]
    pose = (*grid.to_world(int(i), int(j)), emb.camera_height, float(rng.uniform(-math.pi, math.pi)))
    frames, poses, commands, collided = [], [], [], []
    for leg in range(run.legs):
        goal = _leg_goal(grid, np.asarray(pose[:2]), rng)
        if goal is None:
            break
        task = NavTask(task_id=f"corpus_{run.index:06d}_{leg}", category="explore", instruction="", embodiment=emb.name,
                       scene_seed=run.seed, scene_kind=kind, start_pose=tuple(float(v) for v in pose),
                       goal=NavGoal((float(goal[0]), float(goal[1])), GOAL_RADIUS), max_steps=LEG_STEPS, split=SPLITS[0])
        sim = NavSim(scene, emb, task.start_pose, run.image_size)
        try:
            rollout = run_expert(task, sim=sim)
            if len(rollout.commands) == 0:
                break
            render = render_route(task, rollout.commands, sim=sim)
        finally:
            sim.close()
        first = 0 if not frames else 1  # a leg starts where the last one ended: drop the repeated frame
        frames += list(render.frames[first:])
        poses += list(render.poses[first:])
        commands += [emb.to_physical(c) for c in rollout.commands]
        collided += [False] * (len(rollout.commands) - 1) + [render.collided]
        pose = tuple(float(v) for v in render.poses[-1])
        if render.collided or not render.reached_goal:
            break
    if not commands:
        raise ValueError(f"scene seed {run.seed}: the expert found no leg to drive")
    return {"frames": np.stack(frames), "poses": np.stack(poses), "commands": np.stack(commands),
            "collided": np.array(collided + [collided[-1]], dtype=bool)}


def write_recon_file(path: Path, data: dict[str, np.ndarray], rate_hz: float) -> int:
    """Sample `data` (at the sim's FPS) at `rate_hz` into a RECON HDF5 file; returns the samples written."""
    n = len(data["frames"])
    idx = np.unique(np.round(np.arange(0, (n - 1) / FPS + 1e-9, 1.0 / rate_hz) * FPS).astype(int))
    cmd = np.concatenate([data["commands"], np.zeros((1, 3))])  # the last frame has no command: at rest
    tmp = path.with_name(f".{path.name}.partial")
    with h5py.File(tmp, "w") as f:
        jpeg = [np.frombuffer(cv2.imencode(".jpg", cv2.cvtColor(data["frames"][i], cv2.COLOR_RGB2BGR),
                                           [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1], dtype=np.uint8) for i in idx]
        images = f.create_dataset(IMAGES, (len(idx),), dtype=h5py.vlen_dtype(np.uint8))
        for k, b in enumerate(jpeg):
            images[k] = b
        position = data["poses"][idx, :3].copy()
        position[:, 2] = 0.0  # the base's height: a ground robot's is the floor
        f.create_dataset(POSITION, data=position)
        f.create_dataset(YAW, data=data["poses"][idx, 3])
        f.create_dataset(CMD_LINEAR, data=cmd[idx, 0])
        f.create_dataset(CMD_ANGULAR, data=cmd[idx, 2])
        f.create_dataset(COLLISION, data=data["collided"][idx])
    os.replace(tmp, path)
    return len(idx)


def _make(args: tuple[CorpusRun, str]) -> tuple[int, int, str | None]:
    run, out = args
    try:
        samples = write_recon_file(Path(out) / file_name(run.index), simulate_run(run), run.rate_hz)
        return run.index, samples, None
    except ValueError as err:  # a scene with nowhere to go: reported, and the corpus goes on
        return run.index, 0, str(err)


def build_corpus(out: Path, episodes: int, workers: int = 2, legs: int = 3, rate_hz: float = DEFAULT_SOURCE_RATE,
                 image_size: int = 224, start: int = 0) -> dict[str, float | int | list]:
    """Write runs `start .. start+episodes-1` into `out` (skipping those already there); returns a summary."""
    if episodes < 1 or legs < 1 or rate_hz <= 0 or workers < 0:
        raise ValueError(f"--episodes {episodes}, --legs {legs}, --rate {rate_hz}, --workers {workers}: give "
                         "at least one episode and leg, a positive rate and 0 or more workers")
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".*.partial"):  # a killed run's unfinished file
        stale.unlink()
    runs = [CorpusRun(i, legs, rate_hz, image_size) for i in range(start, start + episodes)]
    todo = [r for r in runs if not (out / file_name(r.index)).exists()]
    t0 = time.perf_counter()
    samples, failed = 0, []
    jobs = [(r, str(out)) for r in todo]
    pool = multiprocessing.get_context("forkserver").Pool(workers) if workers > 1 else None
    with tqdm(total=len(runs), initial=len(runs) - len(todo), desc="sim_recon", unit="run") as bar, \
            pool if pool is not None else contextlib.nullcontext():
        for index, n, err in (pool.imap_unordered(_make, jobs) if pool is not None else map(_make, jobs)):
            samples += n
            failed += [f"{index}: {err}"] if err else []
            bar.update(1)
    usage = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    summary = {"files": len(list(out.glob("sim_recon_*.hdf5"))), "this_run_files": len(todo) - len(failed),
               "this_run_samples": samples, "this_run_s": round(time.perf_counter() - t0, 1), "rate_hz": rate_hz,
               "peak_rss_mb": round(usage / 1024, 1), "failed": failed}
    (out / "sim_recon_summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="folder of RECON HDF5 files")
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--start", type=int, default=0, help="index of the first run (runs are fixed by their index)")
    ap.add_argument("--legs", type=int, default=3, help="legs between random free points per run")
    ap.add_argument("--rate", type=float, default=DEFAULT_SOURCE_RATE, help="samples per second in the files (Hz)")
    ap.add_argument("--image-size", type=int, default=224)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    try:
        summary = build_corpus(a.out, a.episodes, a.workers, a.legs, a.rate, a.image_size, a.start)
    except ValueError as err:
        ap.error(str(err))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
