"""Resumable, crash-safe writing of converted episodes into one LeRobotDataset (v3).

Why checkpoints: a v3 dataset appends many episodes to shared parquet/mp4 files whose footers are
only written by `finalize()`, so a killed process leaves the newest files unreadable, and even a clean
exception can land between `save_episode()` and our own bookkeeping. We therefore commit in steps:

1. after every `checkpoint_every` sources: `finalize()`, snapshot the small rewritten metadata files
   (info.json, stats.json, tasks.parquet, the side-car) into `<out>.convert/checkpoint-<n>/`, list every
   data/video/episode-metadata file, then atomically replace `<out>.convert/ledger.json`;
2. re-open with `LeRobotDataset.resume`, which starts *new* data, video and episode-metadata files, so
   files listed by a commit are never modified afterwards.

Opening an output rolls it back to the last commit: snapshot restored, unlisted files deleted. Any
episode written after that commit (a crash between `save_episode` and the ledger, a SIGKILL, a
power cut) disappears and its source is converted again, so reruns never duplicate episodes.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.configs.video import RGBEncoderConfig
from lerobot.datasets import LeRobotDataset

from actionnav import schema
from actionnav.datasets.convert_common import Episode, SourceResult, VelocityLimits
from actionnav.files import atomic_write_json

logger = logging.getLogger(__name__)

LEDGER_VERSION = 1
# Files LeRobot rewrites in place on every episode; everything else it writes is append-only per session.
SNAPSHOT_FILES = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet", schema.SIDECAR_FILE)
APPEND_ONLY_DIRS = ("data", "videos", "meta/episodes")
STAGING_DIR = "images"  # LeRobot's temporary PNG frames before video encoding
VIDEO_BACKEND = "pyav"  # chosen explicitly: torchcodec needs FFmpeg shared libraries this stack may lack


def state_dir_for(out: Path) -> Path:
    """Progress state lives next to the dataset, not inside it, so it is never uploaded with it."""
    return out.parent / f"{out.name}.convert"


def _listed_files(root: Path) -> list[str]:
    files: list[str] = []
    for sub in APPEND_ONLY_DIRS:
        base = root / sub
        if base.is_dir():
            files += [p.relative_to(root).as_posix() for p in sorted(base.rglob("*")) if p.is_file()]
    return files


@dataclass
class ConversionOptions:
    """Everything that must match between an interrupted run and its resumption."""

    converter: str
    repo_id: str
    fps: int
    robot_type: str
    embodiment: str
    limits: VelocityLimits
    image_size: int = schema.IMAGE_SIZE
    vcodec: str = "libsvtav1"
    split: str | None = None
    checkpoint_every: int = 50
    extra: dict[str, Any] = field(default_factory=dict)  # converter settings recorded in the side-car

    def identity(self) -> dict[str, Any]:
        """Every setting that shapes the episodes, as JSON types (it is compared with the ledger's copy)."""
        ident = {
            "converter": self.converter,
            "repo_id": self.repo_id,
            "fps": self.fps,
            "robot_type": self.robot_type,
            "embodiment": self.embodiment,
            "image_size": self.image_size,
            "vcodec": self.vcodec,
            "split": self.split,
            "limits": self.limits.to_json(),
            **{f"settings.{k}": v for k, v in self.extra.items()},
        }
        return json.loads(json.dumps(ident, default=str))


def changed_settings(before: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """'name: before -> now' for every setting that differs between two identities."""
    return [f"{k}: {before.get(k)!r} -> {now.get(k)!r}" for k in sorted(set(before) | set(now)) if before.get(k) != now.get(k)]


@dataclass
class Summary:
    converter: str
    out: str
    sources_seen: int = 0
    sources_converted: int = 0
    sources_already_done: int = 0
    episodes_written: int = 0
    frames_written: int = 0
    clipped_actions: int = 0
    skipped: list[dict[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    dataset_episodes: int = 0
    dataset_frames: int = 0
    elapsed_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def render(self) -> str:
        lines = [
            f"[{self.converter}] {self.out}: {self.episodes_written} episodes / {self.frames_written} frames "
            f"written from {self.sources_converted} sources ({self.sources_already_done} already done, "
            f"{len(self.skipped)} skipped); dataset now {self.dataset_episodes} episodes / "
            f"{self.dataset_frames} frames; {self.clipped_actions} action values clipped; "
            f"{self.elapsed_s:.1f}s",
        ]
        lines += [f"  SKIPPED {s['source']}: {s['reason']}" for s in self.skipped]
        return "\n".join(lines)


class ResumableDatasetWriter:
    """Owns the output dataset for one converter run; use as a context manager."""

    def __init__(self, out: Path, options: ConversionOptions):
        self.out = Path(out)
        self.options = options
        self.state = state_dir_for(self.out)
        self.ledger_path = self.state / "ledger.json"
        self.summary = Summary(converter=options.converter, out=str(self.out))
        self._dataset: LeRobotDataset | None = None
        self._committed: dict[str, Any] | None = None
        self._sidecar: dict[str, Any] = {}
        self._uncommitted_sources: dict[str, list[int]] = {}
        self._sources_since_commit = 0
        self._partial = False  # True while a source's episodes are only partly saved
        self._t0 = time.monotonic()

    # -- lifecycle --------------------------------------------------------------------------

    def __enter__(self) -> ResumableDatasetWriter:
        self.state.mkdir(parents=True, exist_ok=True)
        ledger = json.loads(self.ledger_path.read_text()) if self.ledger_path.exists() else None
        if ledger is None:
            if self.out.exists() and any(self.out.iterdir()):
                raise FileExistsError(
                    f"{self.out} exists and has no conversion ledger at {self.ledger_path}; "
                    "refusing to write into a dataset this converter did not create (pick a new --out)"
                )
        elif ledger.get("identity") != self.options.identity():
            changed = changed_settings(ledger.get("identity") or {}, self.options.identity())
            raise ValueError(
                f"{self.out} was started with other settings ({'; '.join(changed)}); resuming would mix "
                "episodes made two ways: rerun with the first run's options or pick a new --out"
            )
        self._committed = None if ledger is None else ledger.get("committed")
        if self._committed is None or self._committed["total_episodes"] == 0:
            self._create_fresh()  # LeRobot cannot resume a dataset without episodes
        else:
            self._rollback_and_resume()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            if self._dataset is not None:
                self._dataset.finalize()  # always: an unfinalized v3 dataset has footer-less parquet files
        finally:
            if exc_type is None or not self._partial:
                self._commit()
            else:
                logger.error("interrupted inside a source: the next run rolls back to the last commit")
            self.summary.elapsed_s = round(time.monotonic() - self._t0, 3)
            atomic_write_json(self.state / "summary.json", self.summary.to_json(), indent=2)

    # -- public -----------------------------------------------------------------------------

    def is_done(self, source: str) -> bool:
        return self._committed is not None and source in self._committed["sources"]

    @property
    def summary_path(self) -> Path:
        return self.state / "summary.json"

    def write(self, result: SourceResult) -> None:
        """Write all episodes of one source (or record why it was skipped); commits periodically."""
        self.summary.sources_seen += 1
        self.summary.notes += [f"{result.source}: {n}" for n in result.notes]
        if result.error is not None:
            logger.info("skipping %s: %s", result.source, result.error)
            self.summary.skipped.append({"source": result.source, "reason": result.error})
        else:
            self._write_episodes(result)
        self._sources_since_commit += 1
        if self._sources_since_commit >= self.options.checkpoint_every and self._dataset.meta.total_episodes:
            self._dataset.finalize()
            self._commit()
            self._open_resume()

    # -- internals --------------------------------------------------------------------------

    def _write_episodes(self, result: SourceResult) -> None:
        assert self._dataset is not None
        indices: list[int] = []
        self._partial = True
        for episode in result.episodes:
            index = self._dataset.meta.total_episodes
            self._add_episode(episode)
            self._dataset.save_episode(parallel_encoding=False)
            indices.append(index)
            self._sidecar["episodes"].append(
                {
                    "episode_index": index,
                    "source_file": result.source,
                    "embodiment": self.options.embodiment,
                    "split": self.options.split,
                    "length": len(episode),
                    **episode.info,
                }
            )
            if self.options.split is not None:
                self._sidecar["splits"].setdefault(self.options.split, []).append(index)
            self.summary.episodes_written += 1
            self.summary.frames_written += len(episode)
        self._uncommitted_sources[result.source] = indices
        self._partial = False
        self.summary.sources_converted += 1
        self.summary.clipped_actions += result.clipped_actions

    def _add_episode(self, episode: Episode) -> None:
        bad = np.flatnonzero(~np.isfinite(episode.action).all(axis=1))
        if bad.size:  # converters drop non-finite samples; an episode that still has one is never written
            raise ValueError(f"episode of {episode.task!r} has non-finite actions at frames {bad[:8].tolist()}")
        for t in range(len(episode)):
            frame = episode.frames[t]
            self._dataset.add_frame(
                {
                    schema.LIVE_IMAGE: frame,
                    schema.REFERENCE_IMAGE: frame,  # a recorded demonstration is its own reference
                    schema.STATE: episode.state[t],
                    schema.ACTION: episode.action[t],
                    schema.TASK: episode.task,
                }
            )

    def _encoder(self) -> RGBEncoderConfig:
        return RGBEncoderConfig(vcodec=self.options.vcodec)

    def _create_fresh(self) -> None:
        if self.out.exists():
            shutil.rmtree(self.out)  # only reached for an output this converter started and never committed
        self._dataset = LeRobotDataset.create(
            repo_id=self.options.repo_id,
            fps=self.options.fps,
            features=schema.dataset_features(self.options.image_size),
            root=self.out,
            robot_type=self.options.robot_type,
            use_videos=True,
            video_backend=VIDEO_BACKEND,
            rgb_encoder=self._encoder(),
        )
        self._sidecar = {
            "converter": self.options.converter,
            "embodiment": self.options.embodiment,
            "robot_type": self.options.robot_type,
            "fps": self.options.fps,
            "limits": self.options.limits.to_json(),
            "settings": self.options.extra,
            "splits": {},
            "episodes": [],
        }
        ledger = {"version": LEDGER_VERSION, "identity": self.options.identity(), "committed": self._committed}
        atomic_write_json(self.ledger_path, ledger, indent=2)

    def _rollback_and_resume(self) -> None:
        committed = self._committed
        assert committed is not None
        snapshot = self.state / committed["checkpoint"]
        for rel in SNAPSHOT_FILES:
            src = snapshot / rel
            if src.exists():
                (self.out / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, self.out / rel)
        keep = set(committed["files"])
        missing = [f for f in keep if not (self.out / f).exists()]
        if missing:
            raise FileNotFoundError(f"{self.out} lost committed files {missing[:5]}; cannot resume, start anew")
        removed = [f for f in _listed_files(self.out) if f not in keep]
        for rel in removed:
            (self.out / rel).unlink()
        shutil.rmtree(self.out / STAGING_DIR, ignore_errors=True)
        if removed:
            logger.warning("rolled %s back to its last commit (removed %d uncommitted files)", self.out, len(removed))
        self._sidecar = json.loads((self.out / schema.SIDECAR_FILE).read_text())
        self.summary.sources_already_done = len(committed["sources"])
        self._open_resume()
        if self._dataset.meta.total_episodes != committed["total_episodes"]:
            raise RuntimeError(
                f"{self.out} holds {self._dataset.meta.total_episodes} episodes but the ledger committed "
                f"{committed['total_episodes']}; the output was modified outside the converter"
            )

    def _open_resume(self) -> None:
        self._dataset = LeRobotDataset.resume(
            repo_id=self.options.repo_id,
            root=self.out,
            video_backend=VIDEO_BACKEND,
            rgb_encoder=self._encoder(),
        )

    def _commit(self) -> None:
        if self._dataset is None:
            return
        meta = self._dataset.meta
        atomic_write_json(self.out / schema.SIDECAR_FILE, self._sidecar, indent=2)
        sources = dict(self._committed["sources"]) if self._committed else {}
        sources.update(self._uncommitted_sources)
        seq = (self._committed["seq"] + 1) if self._committed else 1
        name = f"checkpoint-{seq:06d}"
        snap = self.state / name
        shutil.rmtree(snap, ignore_errors=True)
        for rel in SNAPSHOT_FILES:
            if (self.out / rel).exists():
                (snap / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(self.out / rel, snap / rel)
        committed = {
            "seq": seq,
            "checkpoint": name,
            "sources": sources,
            "total_episodes": meta.total_episodes,
            "total_frames": meta.total_frames,
            "files": _listed_files(self.out),
        }
        ledger = {"version": LEDGER_VERSION, "identity": self.options.identity(), "committed": committed}
        atomic_write_json(self.ledger_path, ledger, indent=2)
        for old in self.state.glob("checkpoint-*"):
            if old.name != name:
                shutil.rmtree(old, ignore_errors=True)
        self._committed = committed
        self._uncommitted_sources = {}
        self._sources_since_commit = 0
        self.summary.dataset_episodes = meta.total_episodes
        self.summary.dataset_frames = meta.total_frames
