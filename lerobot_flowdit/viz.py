"""Rerun recordings of navigation episodes: what the robot saw, planned, did, and where it went.

Each episode lives under `episodes/<name>/` with a `step` timeline: the reference video, the live
camera, every predicted action chunk, the executed velocities, a top-down map (expert path, executed
path, goal region) and, when Stage I produced the reference, its iterations with scores and critiques.
Recordings are saved as .rrd (`rerun file.rrd` opens them) and streamed live when a viewer is given.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

AXES = ("vx", "vy", "omega")


@dataclass
class EpisodeLog:
    """Everything one episode contributes to a recording (arrays indexed by control step)."""

    name: str
    instruction: str
    executed: np.ndarray  # (T, 3) commands sent to the robot, normalised
    path: np.ndarray  # (T+1, 2) executed x, y in metres
    reference_frames: np.ndarray | None = None  # (T_ref, H, W, 3) uint8
    live_frames: np.ndarray | None = None  # (T+1, H, W, 3) uint8
    chunks: np.ndarray | None = None  # (T, H_act, 3) predicted blocks
    expert_path: np.ndarray | None = None  # (N, 2)
    goal: tuple[float, float, float] | None = None  # x, y, radius
    metrics: dict[str, Any] = field(default_factory=dict)
    stage1_iterations: Sequence[dict[str, Any]] = ()


def _log_static(rec: rr.RecordingStream, base: str, ep: EpisodeLog) -> None:
    rec.log(f"{base}/instruction", rr.TextDocument(ep.instruction), static=True)
    if ep.expert_path is not None and len(ep.expert_path) > 1:
        rec.log(f"{base}/map/expert_path", rr.LineStrips2D([ep.expert_path], colors=[[80, 160, 255]]), static=True)
    if ep.goal is not None:
        x, y, r = ep.goal
        rec.log(f"{base}/map/goal", rr.Ellipses2D(centers=[[x, y]], half_sizes=[[r, r]], colors=[[60, 200, 90]]),
                static=True)
    if ep.metrics:
        lines = "\n".join(f"- **{k}**: {v}" for k, v in ep.metrics.items())
        rec.log(f"{base}/metrics", rr.TextDocument(lines, media_type=rr.MediaType.MARKDOWN), static=True)
    for it in ep.stage1_iterations:
        rec.set_time("stage1_iteration", sequence=int(it.get("iteration", 0)))
        scores = it.get("scores") or {}
        for key in ("PA", "PP", "VQ"):
            if key in scores and scores[key] is not None:
                rec.log(f"{base}/stage1/scores/{key}", rr.Scalars(float(scores[key])))
        text = f"generator={it.get('generator')} bottleneck={it.get('bottleneck')}\nprompt: {it.get('prompt')}\n" \
               f"critique: {it.get('critique')}"
        rec.log(f"{base}/stage1/log", rr.TextLog(text))


def log_episode(rec: rr.RecordingStream, ep: EpisodeLog) -> None:
    base = f"episodes/{ep.name}"
    _log_static(rec, base, ep)
    steps = len(ep.executed)
    if ep.chunks is not None:  # one line per horizon step of each planned block
        for axis in AXES:
            names = [f"{axis} t+{h}" for h in range(ep.chunks.shape[1])]
            rec.log(f"{base}/velocity/planned_chunk/{axis}", rr.SeriesLines(names=names), static=True)
    for t in range(steps + 1):
        rec.set_time("step", sequence=t)
        if ep.reference_frames is not None and len(ep.reference_frames):
            rec.log(f"{base}/camera/reference", rr.Image(ep.reference_frames[min(t, len(ep.reference_frames) - 1)]))
        if ep.live_frames is not None and t < len(ep.live_frames):
            rec.log(f"{base}/camera/live", rr.Image(ep.live_frames[t]))
        if t < len(ep.path):
            rec.log(f"{base}/map/executed_path", rr.LineStrips2D([ep.path[: t + 1]], colors=[[255, 120, 40]]))
            rec.log(f"{base}/map/robot", rr.Points2D([ep.path[t]], radii=[0.12], colors=[[255, 60, 40]]))
        if t < steps:
            for i, axis in enumerate(AXES):
                rec.log(f"{base}/velocity/executed/{axis}", rr.Scalars(float(ep.executed[t, i])))
            if ep.chunks is not None:
                for i, axis in enumerate(AXES):
                    rec.log(f"{base}/velocity/planned_chunk/{axis}", rr.Scalars(ep.chunks[t, :, i].astype(float)))


def save_recording(episodes: Iterable[EpisodeLog], path: str | Path, live: str | None = None) -> Path:
    """Write the episodes to `path` (.rrd); with `live` (a rerun gRPC URL) also stream them to a viewer."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("action_agent")
    sinks = [rr.FileSink(str(path))] + ([rr.GrpcSink(live)] if live else [])
    rec.set_sinks(*sinks)
    for ep in episodes:
        log_episode(rec, ep)
    rec.flush()
    rec.disconnect()
    return path
