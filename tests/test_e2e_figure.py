"""benchmarks/e2e_figure.py: the README's strip figure, composed from synthetic clips and a synthetic demo folder."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import e2e_figure  # noqa: E402


def _clip(n: int, size: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def test_progress_indices_span_each_clip():
    assert e2e_figure.progress_indices(50, 6).tolist() == [0, 10, 20, 29, 39, 49]
    assert e2e_figure.progress_indices(1, 3).tolist() == [0, 0, 0]
    with pytest.raises(ValueError):
        e2e_figure.progress_indices(0, 6)


def test_compose_strip_shapes_and_frames(tmp_path):
    reference, robot = _clip(50, 224, 0), _clip(13, 96, 1)  # different lengths and sizes
    size, n = 64, 5
    image = e2e_figure.compose_strip(reference, robot, n=n, title="Face the red marker behind you. " * 6,
                                     row_notes=("judge: accepted", "failure: collided"), frame_size=size,
                                     footer="made by benchmarks/e2e_figure.py")
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[1] == 2 * 12 + n * size + (n - 1) * 4
    bare = e2e_figure.compose_strip(reference, robot, n=n, frame_size=size)
    assert bare.shape[1] == image.shape[1] and bare.shape[0] < image.shape[0]  # a wrapped title adds height
    x, y = 12 + (n - 1) * (size + 4), bare.shape[0] - 12 - size  # the last robot frame, bottom right
    tile = np.asarray(Image.fromarray(robot[-1]).resize((size, size), Image.Resampling.LANCZOS))
    assert np.array_equal(bare[y + 20:y + size, x:x + size], tile[20:])  # below its time stamp
    out = e2e_figure.save_png(image, tmp_path / "figs" / "strip.png")
    assert Image.open(out).size == (image.shape[1], image.shape[0])


def test_main_reads_a_demo_folder(tmp_path, capsys):
    from stage1_agent.video_io import write_mp4

    demo, task = tmp_path / "demo", "g1_val_turning_001"
    folder = demo / "stage1" / "tasks" / task
    folder.mkdir(parents=True)
    write_mp4(folder / "video.mp4", _clip(8, 32, 2), 10)
    (folder / "report.json").write_text(json.dumps({"instruction": "Face the red marker behind you.", "passed": True,
                                                    "iterations": 2, "video": "video.mp4", "facts": {"success": True}}))
    evals = demo / "eval_closed_loop"
    video = evals / "videos" / "turning_1" / "eval_episode_0.mp4"
    write_mp4(video, _clip(11, 32, 3), 10)
    (evals / "actionnav_episodes.jsonl").write_text(json.dumps(
        {"task_id": task, "category": "turning", "success": 0.0, "collided": 1.0, "steps": 11.0,
         "goal_distance_m": 1.5}) + "\n")
    moved = "/elsewhere/eval_closed_loop/videos/turning_1/eval_episode_0.mp4"  # the demo folder was moved
    (evals / "eval_info.json").write_text(json.dumps({"per_task": [
        {"task_group": "turning", "task_id": 1, "metrics": {"video_paths": [moved]}}]}))
    out = tmp_path / "strip.png"
    assert e2e_figure.main(["--demo-dir", str(demo), "--task-id", task, "--out", str(out), "--frames", "4",
                            "--frame-size", "48"]) == 0
    assert out.exists() and str(out) in capsys.readouterr().out
    with pytest.raises(SystemExit, match="not in"):
        e2e_figure.main(["--demo-dir", str(demo), "--task-id", "g1_val_turning_009", "--out", str(out)])


def test_missing_demo_says_run_the_demo(tmp_path):
    with pytest.raises(SystemExit, match="run `action-agent demo"):
        e2e_figure.main(["--demo-dir", str(tmp_path / "absent")])
    with pytest.raises(SystemExit, match="run `action-agent demo"):
        e2e_figure.main(["--demo-dir", str(tmp_path)])
