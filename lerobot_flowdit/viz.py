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


def _read_streams(path: str | Path) -> dict[str, dict[str, list]]:
    """{entity path: {component column: values ordered by step}} for every stream in an .rrd file."""
    from rerun.experimental import RrdReader

    streams: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        steps = batch.column("step").to_pylist() if "step" in names else [0] * batch.num_rows
        entry = streams.setdefault(str(chunk.entity_path), {})
        for name in (n for n in names if ":" in n):
            entry.setdefault(name, []).extend(zip(steps, batch.column(name).to_pylist(), strict=True))
    for entry in streams.values():
        for name, rows in entry.items():
            entry[name] = [value for _, value in sorted(rows, key=lambda r: r[0])]
    return streams


def _image(column: list, fmt: list, index: int) -> np.ndarray:
    spec = fmt[min(index, len(fmt) - 1)][0]
    return np.asarray(column[index][0], dtype=np.uint8).reshape(spec["height"], spec["width"], -1)


def frame_dump(path: str | Path, out: str | Path, n_frames: int = 4) -> Path:
    """Read a recording back from its .rrd and draw what the viewer shows into one PNG per episode.

    Rows: reference and live camera at `n_frames` evenly spaced steps; the top-down map (expert path,
    executed path, goal region); the executed velocities. Everything comes from the file, not memory.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    streams = _read_streams(path)
    episodes = sorted({p.split("/")[2] for p in streams if p.startswith("/episodes/")})
    if not episodes:
        raise ValueError(f"{path} holds no episodes/<name>/ streams: was it written by lerobot_flowdit.viz?")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(3 * n_frames, 6.6 * len(episodes)))
    grid = fig.add_gridspec(3 * len(episodes), n_frames)
    for e, name in enumerate(episodes):
        base = f"/episodes/{name}"
        for r, cam in enumerate(("reference", "live")):
            images = streams.get(f"{base}/camera/{cam}", {})
            count = len(images.get("Image:buffer", []))
            for k, idx in enumerate(np.linspace(0, max(count - 1, 0), n_frames).astype(int)):
                ax = fig.add_subplot(grid[3 * e + r, k])
                ax.axis("off")
                if count:
                    ax.imshow(_image(images["Image:buffer"], images["Image:format"], int(idx)))
                    ax.set_title(f"{cam}, step {idx}", fontsize=8)
        ax = fig.add_subplot(grid[3 * e + 2, : n_frames // 2])
        for sub, color, label in (("expert_path", "tab:blue", "expert"), ("executed_path", "tab:orange", "executed")):
            strips = streams.get(f"{base}/map/{sub}", {}).get("LineStrips2D:strips", [])
            if strips:
                xy = np.asarray(strips[-1][0])
                ax.plot(xy[:, 0], xy[:, 1], color=color, label=label)
        goal = streams.get(f"{base}/map/goal", {})
        if goal.get("Ellipses2D:centers"):
            (gx, gy), (gr, _) = goal["Ellipses2D:centers"][0][0], goal["Ellipses2D:half_sizes"][0][0]
            ax.add_patch(Circle((gx, gy), gr, color="tab:green", alpha=0.4, label="goal"))
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
        ax.set_title(f"{name}: top-down map (m)", fontsize=9)
        ax = fig.add_subplot(grid[3 * e + 2, n_frames // 2 :])
        for axis in AXES:
            values = streams.get(f"{base}/velocity/executed/{axis}", {}).get("Scalars:scalars", [])
            ax.plot([v[0] for v in values], label=axis)
        ax.set_ylim(-1.05, 1.05)
        ax.legend(fontsize=7)
        ax.set_title("executed velocities (normalised)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="draw what a recording holds, read back from its .rrd, into a PNG")
    ap.add_argument("rrd", type=Path)
    ap.add_argument("--out", type=Path, default=None, help="PNG path (default: beside the .rrd)")
    ap.add_argument("--frames", type=int, default=4)
    a = ap.parse_args(argv)
    print(frame_dump(a.rrd, a.out or a.rrd.with_suffix(".png"), a.frames))


if __name__ == "__main__":
    main()
