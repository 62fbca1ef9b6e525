"""Build a simulated expert-demonstration LeRobotDataset (v3) from the MuJoCo task suites.

    python -m actionnav.datasets.build_sim --out outputs/datasets/g1_sim --recipe g1_sim

Crash safety: episodes are written into small part datasets next to the output
(`<out>.parts/part_XXXX`), each finalized and then marked done; a killed build (even SIGKILL) loses
at most the part in progress, which is rebuilt on the next run. When every part is done they are merged
with LeRobot's `aggregate_datasets` into `<out>` and the side-car JSON (split, per-episode metadata)
is written. The episode plan is fixed by the arguments, so a resumed build makes identical data.

By default only the training episodes are written (`--splits train`): `lerobot-train` on the folder then
never reads the held-out val suite's tasks. `--splits val --out data/g1_sim_val` writes those into a
dataset of their own (e.g. for `benchmarks/action_accuracy.py`), `--splits train,val` both into one.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import multiprocessing
import shutil
import signal
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from itertools import islice
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from tqdm import tqdm

from actionnav import schema
from actionnav.datasets.sim_episodes import EpisodeData, EpisodePlan, simulate_episode
from actionnav.envs.reference_gap import ReferenceGap, draw_training_gap
from actionnav.envs.tasks import SUITES, apportion, make_task_suite, make_task_variants
from actionnav.files import atomic_write_json

logger = logging.getLogger(__name__)

VIDEO_BACKEND = "pyav"  # explicit: torchcodec needs FFmpeg shared libraries that may be missing here
DONE_MARKER = "done.json"
BUILD_VERSION = 2  # 2: textured surfaces and an absolute near plane (the rendered world changed)


ENCODE_ATTEMPTS = 3
T = TypeVar("T")
R = TypeVar("R")
_END = object()


@dataclass(frozen=True)
class Recipe:
    embodiment: str
    train_episodes: int
    val_episodes: int
    perturb_fraction: float = 0.3
    gap_fraction: float = 0.0  # share of training episodes whose reference differs from the world


RECIPES: dict[str, Recipe] = {
    "g1_sim": Recipe("g1", 162, 41),  # the paper's G1 sim split: 203 episodes, 41 for validation
    # Stage II at scale: 1000 training scenes (each task variant its own seed), mostly perturbed so closed
    # loop sees corrections, and the whole 50-task val suite.
    "g1_sim_large": Recipe("g1", 1000, 50, perturb_fraction=0.8),
    "wheeled_sim": Recipe("wheeled", 48, 12),
    "drone_sim": Recipe("drone", 52, 13),
}


SPLITS = ("train", "val")


class SettingsMismatch(ValueError):
    """`--out` holds a build (finished or not) made with other settings; nothing there is changed."""


@dataclass(frozen=True)
class BuildConfig:
    out: Path
    recipe: str = "g1_sim"
    episodes: int | None = None  # total; split train/val in the recipe's proportion
    embodiment: str | None = None
    perturb_fraction: float | None = None
    gap_fraction: float | None = None
    splits: tuple[str, ...] = ("train",)  # which of the recipe's episodes this build writes
    seed: int = 0
    part_size: int = 8
    workers: int = 2
    repo_id: str | None = None
    vcodec: str = "libsvtav1"

    def __post_init__(self) -> None:
        if self.recipe not in RECIPES:
            raise ValueError(f"unknown recipe {self.recipe!r}; choose from {sorted(RECIPES)}")
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"--episodes {self.episodes}: give at least 1 (or leave it out for the recipe's)")
        if self.part_size < 1:
            raise ValueError(f"--part-size {self.part_size}: give at least 1 episode per part")
        if self.workers < 0:
            raise ValueError(f"--workers {self.workers}: give 0 or more")
        if self.perturb_fraction is not None and not 0.0 <= self.perturb_fraction <= 1.0:  # NaN fails too
            raise ValueError(f"--perturb-fraction {self.perturb_fraction}: give a share in [0, 1]")
        if not self.splits or set(self.splits) - set(SPLITS):
            raise ValueError(f"--splits {','.join(self.splits)}: give one or both of {','.join(SPLITS)}")
        if self.gap_fraction is not None and not 0.0 <= self.gap_fraction <= 1.0:
            raise ValueError(f"--gap-fraction {self.gap_fraction}: give a share in [0, 1]")

    def settings(self) -> dict[str, Any]:
        """What decides the episodes a build makes (its plan digest), for messages."""
        emb, n_train, n_val, frac = self.resolved()
        return {"recipe": self.recipe, "embodiment": emb, "episodes": n_train + n_val, "perturb_fraction": frac,
                "gap_fraction": self.resolved_gap_fraction(), "splits": ",".join(self.splits), "seed": self.seed, "part_size": self.part_size, "vcodec": self.vcodec}

    def resolved_gap_fraction(self) -> float:
        return RECIPES[self.recipe].gap_fraction if self.gap_fraction is None else self.gap_fraction

    def resolved(self) -> tuple[str, int, int, float]:
        r = RECIPES[self.recipe]
        emb = self.embodiment or r.embodiment
        n_train, n_val = r.train_episodes, r.val_episodes
        if self.episodes is not None:
            n_val = int(round(self.episodes * r.val_episodes / (r.train_episodes + r.val_episodes)))
            n_val = min(max(n_val, 1 if self.episodes > 1 else 0), self.episodes)
            n_train = self.episodes - n_val
        frac = r.perturb_fraction if self.perturb_fraction is None else self.perturb_fraction
        return emb, n_train, n_val, frac


def plan_episodes(cfg: BuildConfig) -> list[EpisodePlan]:
    """Deterministic list of episodes: train variants (some perturbed), then held-out val tasks."""
    emb, n_train, n_val, frac = cfg.resolved()
    train = make_task_variants(emb, n_train, split="train", start=cfg.seed * 100_000) if n_train else []
    val = _stratified(make_task_suite(emb, "val"), n_val, emb)
    if n_val > len(val):
        val += make_task_variants(emb, n_val - len(val), split="val", start=cfg.seed * 100_000)
    n_perturb = int(round(frac * len(train)))
    gap_frac = cfg.resolved_gap_fraction()
    plans = []
    for i, t in enumerate(train):  # a reference gap for a share of the training episodes, drawn per episode
        rng = np.random.default_rng([cfg.seed, i, 0x6A9])
        gap = draw_training_gap(rng) if rng.random() < gap_frac else ReferenceGap()
        plans.append(EpisodePlan(i, t, "train", i < n_perturb, cfg.seed, gap))
    plans += [EpisodePlan(len(train) + i, t, "val", False, cfg.seed) for i, t in enumerate(val)]
    return plans


def plans_to_build(cfg: BuildConfig) -> list[EpisodePlan]:
    """The planned episodes of `cfg.splits`, numbered as the dataset will number them (training episodes keep
    their plan index, so their perturbations and gaps do not depend on which splits are written)."""
    kept = [p for p in plan_episodes(cfg) if p.split in cfg.splits]
    return [replace(p, index=i) for i, p in enumerate(kept)]


def _stratified(tasks: list, n: int, emb: str) -> list:
    """`n` of the suite's tasks keeping its category mix (largest remainder)."""
    out = []
    for c, k in apportion(SUITES[emb], min(n, len(tasks))).items():
        out += [t for t in tasks if t.category == c][:k]
    return out


def _plan_digest(cfg: BuildConfig, plans: list[EpisodePlan]) -> str:
    content: dict[str, Any] = {"v": BUILD_VERSION, "vcodec": cfg.vcodec, "part": cfg.part_size,
                               "plans": [[p.task.task_id, p.task.scene_seed, p.split, p.perturb, p.seed] for p in plans]}
    if any(not p.gap.is_identity for p in plans):  # (absent otherwise: builds without gaps keep their digest)
        content["gaps"] = [p.gap.record() for p in plans]
    payload = json.dumps(content)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def parts_dir_for(out: Path) -> Path:
    return out.parent / f"{out.name}.parts"


def _simulate(plan: EpisodePlan) -> tuple[EpisodePlan, EpisodeData]:
    return plan, simulate_episode(plan)


def _episodes(plans: list[EpisodePlan], workers: int) -> Iterator[tuple[EpisodePlan, EpisodeData]]:
    """Simulate in `workers` processes (in order) while the main process encodes videos."""
    if workers <= 1:
        for p in plans:
            yield _simulate(p)
        return
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["actionnav.datasets.sim_episodes"])
    with ctx.Pool(workers, initializer=_ignore_sigint) as pool:
        yield from ordered_ahead(pool, _simulate, plans, ahead=2 * workers)


def ordered_ahead(pool: Any, fn: Callable[[T], R], items: Iterable[T], ahead: int) -> Iterator[R]:
    """`pool.imap(fn, items)` that keeps at most `ahead` items in flight.

    `imap` submits everything at once, so workers faster than the encoder fill the parent's memory with
    finished episodes (about 20 MB each at 224 px: halfway through a 1050-episode build the parent held 6 GB)."""
    pending: deque = deque()
    source = iter(items)
    for item in islice(source, max(1, ahead)):
        pending.append(pool.apply_async(fn, (item,)))
    while pending:
        done = pending.popleft().get()
        nxt = next(source, _END)
        if nxt is not _END:
            pending.append(pool.apply_async(fn, (nxt,)))
        yield done


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides how to stop


def _write_part(cfg: BuildConfig, part_root: Path, items: list[tuple[EpisodePlan, EpisodeData]],
                robot_type: str, streaming: bool = True) -> list[dict[str, Any]]:
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset.create(
        repo_id=cfg.repo_id or f"local/actionnav_{cfg.recipe}", fps=schema.FPS, features=schema.dataset_features(),
        root=part_root, robot_type=robot_type, use_videos=True, video_backend=VIDEO_BACKEND,
        rgb_encoder=RGBEncoderConfig(vcodec=cfg.vcodec),
        # Encode while frames arrive: no temporary PNGs and no encoder process pool per episode. LeRobot's
        # streaming encoder drops a frame when its queue is full (it was made for live recording), and here
        # frames come faster than AV1 encodes them: a queue that holds a whole episode drops none.
        streaming_encoding=streaming, encoder_queue_maxsize=max(data.length for _, data in items) + 1,
    )
    records: list[dict[str, Any]] = []
    try:
        for plan, data in items:
            for t in range(data.length):
                ds.add_frame({
                    schema.LIVE_IMAGE: data.live[t],
                    schema.REFERENCE_IMAGE: data.reference[t],
                    schema.STATE: data.state[t],
                    schema.ACTION: data.action[t],
                    schema.TASK: plan.task.instruction,
                })
            ds.save_episode()
            records.append({
                "episode_index": plan.index, "split": plan.split, "embodiment": plan.task.embodiment,
                "scene_seed": plan.task.scene_seed, "scene_kind": plan.task.scene_kind, "task_id": plan.task.task_id,
                "category": plan.task.category, "instruction": plan.task.instruction, "perturbed": data.perturbed,
                "expert_success": data.success, "length": data.length, "reference_gap": plan.gap.name,
            })
    finally:
        ds.finalize()  # an unfinalized v3 dataset has unreadable parquet files
    return records


def build(cfg: BuildConfig) -> dict[str, Any]:
    """Build (or resume) the dataset at `cfg.out`; returns a summary."""
    out = Path(cfg.out)
    t_start = time.time()
    plans = plans_to_build(cfg)
    if not plans:
        raise ValueError(f"--splits {','.join(cfg.splits)} selects no episode of this recipe and --episodes: "
                         "give more episodes or another split")
    emb = plans[0].task.embodiment
    digest = _plan_digest(cfg, plans)
    if (out / schema.SIDECAR_FILE).exists() and json.loads((out / schema.SIDECAR_FILE).read_text()).get("complete"):
        done = json.loads((out / schema.SIDECAR_FILE).read_text())["summary"]
        if done.get("plan_digest") != digest:
            old = done.get("settings", {})
            changed = [f"{k} {old[k]} -> {v}" for k, v in cfg.settings().items() if k in old and old[k] != v]
            raise SettingsMismatch(f"{out} already holds a finished dataset built with other settings "
                             f"({', '.join(changed) or 'another plan'}); remove it or choose another --out")
        logger.info("%s is already complete", out)
        return done
    parts = parts_dir_for(out)
    parts.mkdir(parents=True, exist_ok=True)
    plan_file = parts / "plan.json"
    if plan_file.exists() and json.loads(plan_file.read_text())["digest"] != digest:
        raise SettingsMismatch(f"{parts} holds an unfinished build with other settings; remove it or choose another --out")
    plan_file.write_text(json.dumps({"digest": digest, "episodes": len(plans)}))

    chunks = [plans[i:i + cfg.part_size] for i in range(0, len(plans), cfg.part_size)]
    todo = [k for k in range(len(chunks)) if not (parts / f"part_{k:04d}" / DONE_MARKER).exists()]
    for k in todo:  # a part without its marker was interrupted: rebuild it from scratch
        shutil.rmtree(parts / f"part_{k:04d}", ignore_errors=True)
    sim_frames_t0 = time.time()
    bar = tqdm(total=len(plans), initial=len(plans) - sum(len(chunks[k]) for k in todo), desc=f"build_sim {cfg.recipe}", unit="ep")
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)  # SIGTERM: finalize like Ctrl-C
    episodes = _episodes([p for k in todo for p in chunks[k]], cfg.workers)
    try:
        for k in todo:
            root = parts / f"part_{k:04d}"
            items = []
            for _ in chunks[k]:
                items.append(next(episodes))
                bar.update(1)
            for attempt in range(1, ENCODE_ATTEMPTS + 1):
                # a video still short of frames is encoded again, per episode (the slow, safe path)
                records = _write_part(cfg, root, items, emb, streaming=attempt == 1)
                short = _short_videos(root)
                if not short:
                    break
                logger.warning("%s: videos with missing frames (%s); encoding the part again (%d/%d)",
                               root.name, ", ".join(short), attempt, ENCODE_ATTEMPTS)
                shutil.rmtree(root)
            else:
                raise RuntimeError(f"{root}: the video encoder kept losing frames ({', '.join(short)}); "
                                   "try another --vcodec (e.g. libx264)")
            (root / DONE_MARKER).write_text(json.dumps({"episodes": records}))
    finally:
        bar.close()
        episodes.close()
        signal.signal(signal.SIGTERM, previous)
    build_s = time.time() - sim_frames_t0
    summary = _merge(cfg, out, parts, len(chunks), digest)
    built = sum(len(chunks[k]) for k in todo)
    frames = sum(r["length"] for k in todo for r in json.loads((parts / f"part_{k:04d}" / DONE_MARKER).read_text())["episodes"])
    summary.update({"elapsed_s": round(time.time() - t_start, 1), "this_run_build_s": round(build_s, 1),
                    "this_run_episodes": built, "this_run_frames_per_s": round(frames / max(build_s, 1e-9), 1),
                    "workers": cfg.workers})
    _write_sidecar(out, summary, parts, len(chunks), complete=True)
    shutil.rmtree(parts, ignore_errors=True)
    return summary


def _short_videos(root: Path) -> list[str]:
    """'episode N key' for every episode whose encoded video holds fewer frames than the episode has rows.

    The streaming encoder has been seen to drop the last frame of a file now and then; a dataset with a
    short video fails much later, inside training, so it is caught here.
    """
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata("local/part", root=root)
    out = []
    for ep in meta.episodes:
        for key in meta.video_keys:
            frames = round((float(ep[f"videos/{key}/to_timestamp"]) - float(ep[f"videos/{key}/from_timestamp"])) * meta.fps)
            if frames < int(ep["length"]):
                out.append(f"episode {ep['episode_index']} {key}")
    return out


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _merge(cfg: BuildConfig, out: Path, parts: Path, n_parts: int, digest: str) -> dict[str, Any]:
    from lerobot.datasets.aggregate import aggregate_datasets

    if out.exists():  # an earlier merge was interrupted
        shutil.rmtree(out)
    repo = cfg.repo_id or f"local/actionnav_{cfg.recipe}"
    roots = [parts / f"part_{k:04d}" for k in range(n_parts)]
    aggregate_datasets(repo_ids=[repo] * n_parts, aggr_repo_id=repo, roots=roots, aggr_root=out)
    records = [r for root in roots for r in json.loads((root / DONE_MARKER).read_text())["episodes"]]
    return {"recipe": cfg.recipe, "repo_id": repo, "episodes": len(records),
            "frames": sum(r["length"] for r in records), "plan_digest": digest, "settings": cfg.settings()}


def _write_sidecar(out: Path, summary: dict[str, Any], parts: Path, n_parts: int, complete: bool) -> None:
    records = [r for k in range(n_parts) for r in json.loads((parts / f"part_{k:04d}" / DONE_MARKER).read_text())["episodes"]]
    sidecar = {
        "source": "actionnav.datasets.build_sim",
        "fps": schema.FPS,
        "splits": {s: [r["episode_index"] for r in records if r["split"] == s] for s in ("train", "val")},
        "episodes": records,
        "summary": summary,
        "complete": complete,
    }
    atomic_write_json(out / schema.SIDECAR_FILE, sidecar, sort_keys=False)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="dataset root to create")
    ap.add_argument("--recipe", default="g1_sim", choices=sorted(RECIPES))
    ap.add_argument("--episodes", type=int, default=None, help="total episodes (default: the recipe's)")
    ap.add_argument("--embodiment", default=None, choices=sorted({r.embodiment for r in RECIPES.values()}))
    ap.add_argument("--perturb-fraction", type=float, default=None, help="share of training episodes with drift")
    ap.add_argument("--gap-fraction", type=float, default=None,
                    help="share of training episodes whose reference is rendered with another look (train set), "
                         "start or camera than the live episode (actionnav.envs.reference_gap)")
    ap.add_argument("--splits", default="train",
                    help="which of the recipe's episodes to write: train (default; the val suite's tasks stay out of "
                         "the training set), val, or train,val")
    ap.add_argument("--seed", type=int, default=0, help="selects the training task variants and perturbations")
    ap.add_argument("--part-size", type=int, default=8, help="episodes per crash-safe part")
    ap.add_argument("--workers", type=int, default=2, help="simulation processes (0/1: in-process)")
    ap.add_argument("--repo-id", default=None)
    ap.add_argument("--vcodec", default="libsvtav1")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    try:
        cfg = BuildConfig(out=a.out, recipe=a.recipe, episodes=a.episodes, embodiment=a.embodiment,
                          perturb_fraction=a.perturb_fraction, gap_fraction=a.gap_fraction,
                          splits=tuple(x.strip() for x in a.splits.split(",") if x.strip()), seed=a.seed, part_size=a.part_size, workers=a.workers,
                          repo_id=a.repo_id, vcodec=a.vcodec)
    except ValueError as err:
        ap.error(str(err))
    try:
        summary = build(cfg)
    except ValueError as err:  # SettingsMismatch too
        ap.error(str(err))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
