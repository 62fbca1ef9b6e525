"""The README's figure: one task's imagined Stage I clip above the robot's closed-loop run, from the demo's files.

    .venv/bin/action-agent demo                                   # writes outputs/demo (once)
    .venv/bin/python benchmarks/e2e_figure.py --demo-dir outputs/demo --task-id g1_val_turning_001 \\
        --out docs/figures/e2e_strip.png

Top row: `--frames` frames of the reference video Stage I returned for the task (`stage1/tasks/<id>/video.mp4`,
the clip the demo's goal-video dataset holds), evenly spaced from its first to its last frame. Bottom row: the
live camera of the robot in the demo's closed-loop `lerobot-eval` episode on that reference
(`eval_closed_loop/videos/<category>_<k>/eval_episode_0.mp4`), at the same fractions of its own length. The
text comes from the same files: the instruction, the judge's verdict and the simulator's check of the clip
(the task's `report.json`, the check read only after the loop), and the episode's outcome
(`eval_closed_loop/actionnav_episodes.jsonl`). Nothing is simulated or re-rendered here.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

DEFAULT_TASK = "g1_val_turning_001"  # the README's figure (`--quick` runs only the tasks ending in _000)
ROW_LABELS = ("imagined (Stage I)", "robot (FlowDiT, closed loop)")
BG, FG, DIM = (255, 255, 255), (20, 20, 20), (90, 90, 90)
GOOD, BAD = (20, 120, 40), (170, 30, 30)


@dataclass
class TaskRun:
    """What the demo wrote about one task: both clips (T, H, W, 3) uint8 and their outcome."""

    task_id: str
    instruction: str
    reference: np.ndarray
    reference_fps: int
    robot: np.ndarray
    robot_fps: int
    judge_passed: bool
    reference_reaches_goal: bool | None  # the simulator's check of the clip, read after the loop
    iterations: int
    success: bool
    collided: bool
    steps: int
    goal_distance_m: float


def _missing(what: str, demo_dir: Path) -> SystemExit:
    return SystemExit(f"{demo_dir} lacks {what}: run `action-agent demo --out {demo_dir}` first")


def _read_video(path: Path) -> tuple[np.ndarray, int]:
    from stage1_agent.video_io import read_mp4

    return read_mp4(path)


def load_task(demo_dir: Path, task_id: str) -> TaskRun:
    """Read one task's Stage I clip and closed-loop episode from an `action-agent demo --out` folder."""
    demo_dir = Path(demo_dir)
    eval_dir = demo_dir / "eval_closed_loop"
    episodes_file, info_file = eval_dir / "actionnav_episodes.jsonl", eval_dir / "eval_info.json"
    for path in (demo_dir / "stage1" / "tasks", episodes_file, info_file):
        if not path.exists():
            raise _missing(str(path.relative_to(demo_dir)), demo_dir)
    episodes = [json.loads(line) for line in episodes_file.read_text().splitlines() if line.strip()]
    per_task = json.loads(info_file.read_text())["per_task"]
    # lerobot-eval writes both in the same order: one episode per (task_group, task index)
    by_id = {e["task_id"]: (e, p) for e, p in zip(episodes, per_task, strict=False)}
    if task_id not in by_id:
        raise SystemExit(f"task {task_id!r} is not in {episodes_file}; the demo ran: {', '.join(sorted(by_id))}")
    episode, entry = by_id[task_id]
    if entry.get("task_group") != episode.get("category"):
        raise SystemExit(f"{info_file} and {episodes_file} disagree on the order of the episodes")
    video = Path(entry["metrics"]["video_paths"][0])
    if not video.exists():  # the demo folder was moved: the same name under this eval folder
        video = eval_dir / "videos" / video.parent.name / video.name
    task_folder = demo_dir / "stage1" / "tasks" / task_id
    report_file = task_folder / "report.json"
    if not report_file.exists():
        raise _missing(str(report_file.relative_to(demo_dir)), demo_dir)
    report = json.loads(report_file.read_text())
    clip = task_folder / str(report.get("video") or "video.mp4")
    for path in (clip, video):
        if not path.exists():
            raise _missing(str(path.relative_to(demo_dir)) if path.is_relative_to(demo_dir) else str(path), demo_dir)
    reference, reference_fps = _read_video(clip)
    robot, robot_fps = _read_video(video)
    reached = report.get("facts", {}).get("success")
    return TaskRun(
        task_id=task_id, instruction=report["instruction"], reference=reference, reference_fps=reference_fps,
        robot=robot, robot_fps=robot_fps, judge_passed=bool(report["passed"]),
        reference_reaches_goal=None if reached is None else bool(reached), iterations=int(report["iterations"]),
        success=bool(episode["success"]), collided=bool(episode["collided"]), steps=int(episode["steps"]),
        goal_distance_m=float(episode["goal_distance_m"]))


def progress_indices(length: int, n: int) -> np.ndarray:
    """`n` frame indices at evenly spaced fractions 0..1 of a clip of `length` frames (first and last included)."""
    if length < 1 or n < 1:
        raise ValueError(f"need a clip and at least one frame (length={length}, n={n})")
    return np.round(np.linspace(0, length - 1, n)).astype(int)


def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def _fit(frame: np.ndarray, size: int) -> Image.Image:
    image = Image.fromarray(np.asarray(frame, dtype=np.uint8)[..., :3])
    return image.resize((size, size), Image.Resampling.LANCZOS) if image.size != (size, size) else image


def compose_strip(reference: np.ndarray, robot: np.ndarray, *, n: int = 6, title: str = "",
                  row_labels: tuple[str, str] = ROW_LABELS, row_notes: tuple[str, str] = ("", ""),
                  note_colors: tuple[tuple[int, int, int], tuple[int, int, int]] = (DIM, DIM),
                  fps: tuple[int, int] = (10, 10), frame_size: int = 160, footer: str = "") -> np.ndarray:
    """Two rows of `n` frames: `reference` above, `robot` below, each at the same fractions of its own length.

    Returns the figure as an (H, W, 3) uint8 array. Each frame is labelled with its time in its own clip;
    each row with its label and a note (e.g. its outcome); the title is wrapped to the figure's width.
    """
    pad, gap = 12, 4
    width = 2 * pad + n * frame_size + (n - 1) * gap
    title_font, label_font, small = _font(20), _font(16), _font(12)
    chars = max(20, int(width / 10.5))
    title_lines = textwrap.wrap(title, chars) if title else []
    title_h = 26 * len(title_lines) + (8 if title_lines else 0)
    band_h, header_h, footer_h = 26, 18, (20 if footer else 0)
    height = pad + title_h + header_h + 2 * (band_h + frame_size) + gap + footer_h + pad
    canvas = Image.new("RGB", (width, height), BG)
    draw = ImageDraw.Draw(canvas)
    y = pad
    for line in title_lines:
        draw.text((pad, y), line, fill=FG, font=title_font)
        y += 26
    y += 8 if title_lines else 0
    for k, frac in enumerate(np.linspace(0.0, 1.0, n)):
        draw.text((pad + k * (frame_size + gap), y), f"{100 * frac:.0f}% of the clip", fill=DIM, font=small)
    y += header_h
    for row, (clip, label, note, color, rate) in enumerate(zip((reference, robot), row_labels, row_notes,
                                                                note_colors, fps, strict=True)):
        draw.text((pad, y + 3), label, fill=FG, font=label_font)
        if note:
            x = pad + int(draw.textlength(label, font=label_font)) + 14
            draw.text((x, y + 3), note, fill=color, font=label_font)
        y += band_h
        for k, index in enumerate(progress_indices(len(clip), n)):
            x = pad + k * (frame_size + gap)
            canvas.paste(_fit(clip[index], frame_size), (x, y))
            stamp = f"t={index / max(rate, 1):.1f}s"
            box = draw.textbbox((x + 4, y + 3), stamp, font=small)
            draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(0, 0, 0))
            draw.text((x + 4, y + 3), stamp, fill=(255, 255, 255), font=small)
        y += frame_size + (gap if row == 0 else 0)
    if footer:
        draw.text((pad, y + 4), footer, fill=DIM, font=small)
    return np.asarray(canvas)


def save_png(image: np.ndarray, path: Path, max_kb: int = 300) -> Path:
    """Write a PNG; one over `max_kb` is re-written with a 256-colour palette (sim frames lose little)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    picture = Image.fromarray(image)
    picture.save(path, optimize=True)
    if path.stat().st_size > max_kb * 1024:
        picture.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(path, optimize=True)
    return path


def _notes(run: TaskRun) -> tuple[tuple[str, str], tuple[tuple[int, int, int], tuple[int, int, int]]]:
    reached = {True: "reaches the goal", False: "misses the goal", None: "goal not checked"}[run.reference_reaches_goal]
    judge = "accepted" if run.judge_passed else "not accepted"
    tries = f"{run.iterations} iteration{'s' if run.iterations != 1 else ''}"
    stage1 = f"judge: {judge} after {tries}; simulator, after the loop: the clip {reached}"
    steps = f"{run.steps} steps at {run.robot_fps} Hz"
    if run.success:
        robot = f"success: stopped {run.goal_distance_m:.2f} m from the goal after {steps}"
    else:
        why = (f"collided after {steps}" if run.collided
               else f"ended {run.goal_distance_m:.2f} m from the goal after {steps}")
        robot = f"failure: {why}"
    colors = (GOOD if run.reference_reaches_goal else BAD, GOOD if run.success else BAD)
    return (stage1, robot), colors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="strip figure: a task's imagined Stage I clip above the robot's "
                                             "closed-loop run, read from `action-agent demo`'s outputs")
    ap.add_argument("--demo-dir", type=Path, default=Path("outputs/demo"), help="the demo's --out folder")
    ap.add_argument("--task-id", default=DEFAULT_TASK, help=f"a task the demo evaluated (default {DEFAULT_TASK})")
    ap.add_argument("--out", type=Path, default=Path("docs/figures/e2e_strip.png"))
    ap.add_argument("--frames", type=int, default=6, help="frames per row")
    ap.add_argument("--frame-size", type=int, default=160, help="pixels per frame side")
    a = ap.parse_args(argv)
    if not a.demo_dir.is_dir():
        raise SystemExit(f"{a.demo_dir} does not exist: run `action-agent demo --out {a.demo_dir}` first")
    run = load_task(a.demo_dir, a.task_id)
    notes, colors = _notes(run)
    image = compose_strip(run.reference, run.robot, n=a.frames, title=f"\u201c{run.instruction}\u201d",
                          row_notes=notes, note_colors=colors, fps=(run.reference_fps, run.robot_fps),
                          frame_size=a.frame_size,
                          footer=f"task {run.task_id} of `action-agent demo`; made by benchmarks/e2e_figure.py")
    out = save_png(image, a.out)
    print(f"{out} ({out.stat().st_size / 1024:.0f} KB, {image.shape[1]}x{image.shape[0]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
