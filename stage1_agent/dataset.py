"""Goal-video LeRobotDataset (one episode per Stage I task) and merging of shard datasets.

Episodes follow `actionnav.schema`: the reference video is `observation.images.reference`
(also copied to `observation.images.front`, the open-loop convention), state is zeros, actions are
the rehearsal's commands when the clip came from the simulator and zeros otherwise. The side-car
JSON says, per episode, which task it came from, the embodiment, whether it passed and its scores.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from actionnav import schema
from actionnav.files import atomic_write_json, locked
from stage1_agent.generators.frames import fit_image
from stage1_agent.video_io import read_mp4, resample

SIDECAR_KIND = "stage1_goal_videos"


def _episode_frames(folder: Path, report: dict[str, Any], fps: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    frames, native = read_mp4(folder / report["video"])
    frames = resample(frames, native, fps)
    frames = np.stack([fit_image(f, size, size) for f in frames])
    actions = np.zeros((len(frames), 3), np.float32)
    cmd_path = folder / "commands.npy"
    if cmd_path.exists() and native == fps:
        cmds = np.load(cmd_path).astype(np.float32)
        n = min(len(cmds), len(frames))
        actions[:n] = np.clip(cmds[:n], -1.0, 1.0)
    return frames, actions


def build_goal_dataset(reports: list[tuple[Path, dict[str, Any]]], root: Path, repo_id: str = "local/stage1_goal_videos",
                       include_failed: bool = True) -> int:
    """Write (replacing) a dataset at `root` from finished task folders; returns the episode count.

    Built beside `root` and moved into place when whole, under a lock: a crash leaves the last dataset as it
    was, and runs that share one output folder (shards of a suite) write it one at a time."""
    root = Path(root)
    with locked(root):
        partial = root.with_name(root.name + ".partial")
        if partial.exists():
            shutil.rmtree(partial)  # a build a crash cut short
        n = _build(reports, partial, repo_id, include_failed)
        if root.exists():
            shutil.rmtree(root)
        partial.rename(root)
    return n


def _build(reports: list[tuple[Path, dict[str, Any]]], root: Path, repo_id: str, include_failed: bool) -> int:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rows = [(f, r) for f, r in reports if r.get("video") and (include_failed or r["passed"])]
    ds = LeRobotDataset.create(repo_id=repo_id, fps=schema.FPS, features=schema.dataset_features(), root=root,
                               robot_type="stage1_goal_video", use_videos=True)
    episodes = []
    for index, (folder, report) in enumerate(rows):
        frames, actions = _episode_frames(folder, report, schema.FPS, schema.IMAGE_SIZE)
        for frame, action in zip(frames, actions, strict=True):
            ds.add_frame({
                schema.REFERENCE_IMAGE: frame,
                schema.LIVE_IMAGE: frame,
                schema.STATE: np.zeros(len(schema.STATE_NAMES), np.float32),
                schema.ACTION: action,
                schema.TASK: report["instruction"],
            })
        ds.save_episode()
        episodes.append({
            "episode_index": index, "task_id": report["task_id"], "embodiment": report["embodiment"],
            "category": report.get("category", ""), "passed": bool(report["passed"]), "scores": report["scores"],
            "iterations": report["iterations"], "generator": report["generator"], "length": int(len(frames)),
            "facts": report.get("facts", {}),
        })
    ds.finalize()
    write_sidecar(root, episodes)
    return len(episodes)


def write_sidecar(root: Path, episodes: list[dict[str, Any]]) -> None:
    atomic_write_json(root / schema.SIDECAR_FILE, {
        "kind": SIDECAR_KIND,
        "fps": schema.FPS,
        "episodes": episodes,
        "task_ids": {str(e["episode_index"]): e["task_id"] for e in episodes},
    })


def read_sidecar(root: Path) -> dict[str, Any]:
    return json.loads((root / schema.SIDECAR_FILE).read_text())


def merge_goal_datasets(roots: list[Path], out: Path, repo_id: str = "local/stage1_goal_videos") -> int:
    """Aggregate shard datasets with LeRobot's `aggregate_datasets`, renumbering the side-cars in order."""
    from lerobot.datasets.aggregate import aggregate_datasets

    roots = [r for r in roots if (r / "meta" / "info.json").exists()]
    if not roots:
        raise FileNotFoundError("no shard datasets to merge")
    if out.exists():
        shutil.rmtree(out)
    aggregate_datasets(repo_ids=[f"local/shard_{i}" for i in range(len(roots))], aggr_repo_id=repo_id,
                       roots=roots, aggr_root=out)
    episodes, offset = [], 0
    for r in roots:
        side = read_sidecar(r)["episodes"]
        for e in side:
            episodes.append(e | {"episode_index": e["episode_index"] + offset})
        offset += len(side)
    write_sidecar(out, episodes)
    return offset


HUB_FILES = ["data/**", "meta/**", "videos/**"]  # never caches or logs


def push_goal_dataset(root: Path, repo_id: str, private: bool = False) -> None:
    """Publish a goal-video dataset (with its side-car in meta/) through LeRobot's `push_to_hub`.

    The Hub token comes from the environment (`HF_TOKEN`) or the huggingface-cli login, never from here.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if "/" not in repo_id or repo_id.startswith("local/"):
        raise ValueError(f"--repo-id {repo_id!r} is not a Hub repository: give one like 'you/stage1_goal_videos'.")
    dataset = LeRobotDataset(repo_id, root=root)
    dataset.push_to_hub(tags=["action-agent", "stage1", "goal-videos", "navigation"], private=private,
                        allow_patterns=HUB_FILES)
