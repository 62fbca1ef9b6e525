"""The orchestration code for real: no mocks, real `lerobot-train`, `lerobot-eval` and `action-agent suite` runs.

tests/test_subprocs.py, tests/test_report.py and tests/test_learning_curve.py check the same functions with the
subprocesses replaced by fakes; these run them on the tiny random encoders and the toy dataset, with the
smallest sizes the functions allow (2-6 training steps, one task, a few control steps), and check what the real
commands leave behind: checkpoints, training states, episode records, tables.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import psutil
import pytest
import torch
from safetensors.torch import load_file

from actionnav import schema
from actionnav.envs.report import REPORT_FILE, load_records
from lerobot_policy_flowdit import report, subprocs
from lerobot_policy_flowdit.report import EvalRun
from tests.helpers import save_tiny_checkpoint

BIN = Path(sys.executable).parent
EPISODE_KEYS = ("success", "collided", "ate", "da", "spl", "ndtw", "path_length", "steps", "goal_distance_m")


def _tiny_train_flags(repo_id: str, root: Path, backbones) -> list[str]:
    vision, text = backbones
    return ["--policy.type=flowdit", f"--dataset.repo_id={repo_id}", f"--dataset.root={root}",
            f"--policy.vision_backbone={vision}", f"--policy.text_encoder={text}", "--policy.model_preset=tiny",
            "--policy.flow_image_size=32", "--policy.device=cpu", "--policy.push_to_hub=false",
            "--wandb.enable=false", "--batch_size=2", "--num_workers=0", "--log_freq=1"]


def _logged_steps(log: str) -> list[int]:
    """The training steps lerobot-train logged (one line per step with --log_freq=1)."""
    return [int(s) for s in re.findall(r"step:(\d+) smpl:", log)]


def _assert_finite_record(record: dict, max_steps: int) -> None:
    for key in EPISODE_KEYS:
        assert math.isfinite(record[key]), (key, record)
    assert record["success"] in (0.0, 1.0) and record["collided"] in (0.0, 1.0)
    assert 1 <= record["steps"] <= max_steps and record["path_length"] >= 0.0 and 0.0 <= record["da"] <= 1.0
    assert record["ate"] >= 0.0 and record["goal_distance_m"] >= 0.0 and record["nonfinite_stops"] == 0.0


def _zero_initialised_read_out(policy) -> torch.Tensor:
    """The DiT's read-out, which adaLN-Zero initialises to exactly zero: non-zero only once an update ran."""
    return policy.model.dit.final.linear.weight


# --------------------------------------------------------------------------- 1. train_resumable


def _kill_child(name: str) -> None:
    """SIGKILL this process's one child process running `name`."""
    children = [c for c in psutil.Process().children() if any(part.endswith(name) for part in c.cmdline()[:2])]
    assert len(children) == 1, children
    children[0].kill()


def test_train_resumable_resumes_a_killed_lerobot_train_run_and_keeps_only_the_final_checkpoint(
        toy_dataset, tiny_backbones, tmp_path):
    repo_id, root = toy_dataset
    run, log, steps = tmp_path / "run", tmp_path / "logs" / "train.log", 6
    fresh = _tiny_train_flags(repo_id, root, tiny_backbones)
    last = run / "checkpoints" / "last"

    # A fresh run, killed (SIGKILL, no clean-up) as soon as its first crash-recovery checkpoint is complete:
    # lerobot-train points `last` at a checkpoint only after writing all of it.
    with ThreadPoolExecutor(1) as pool:
        first = pool.submit(subprocs.train_resumable, run, steps, fresh, log, 2, "flowdit")
        deadline = time.monotonic() + 300
        while not last.is_symlink():
            assert not first.done(), f"lerobot-train ended before its first checkpoint: {first.exception()}"
            assert time.monotonic() < deadline, "no checkpoint after 300 s"
            time.sleep(0.01)
        _kill_child("lerobot-train")
        with pytest.raises(RuntimeError, match=r"failed \(exit -9\)"):
            first.result(timeout=60)
    killed_at = json.loads((last / "training_state" / "training_step.json").read_text())["step"]
    assert killed_at in (2, 4) and not (run / "checkpoints" / f"{steps:06d}").exists()
    assert set(_logged_steps(log.read_text())) >= set(range(1, killed_at + 1))

    # The same call again resumes (--resume=true from `last`): only the remaining steps are trained.
    ckpt = subprocs.train_resumable(run, steps, fresh, log, 2, "flowdit")
    assert ckpt == run / "checkpoints" / f"{steps:06d}" / "pretrained_model"
    resumed_log = log.read_text()
    assert "'resume': True" in resumed_log
    resumed_log = resumed_log[resumed_log.rindex("'resume': True"):]  # (whether or not the log is appended to)
    assert "Resuming data order at epoch" in resumed_log
    assert _logged_steps(resumed_log) == list(range(killed_at + 1, steps + 1))
    state = json.loads((ckpt.parent / "training_state" / "training_step.json").read_text())
    assert state == {"step": steps, "num_processes": 1, "batch_size": 2}
    # the optimiser went on from its saved state (one made afresh on resume would count only the resumed updates)
    optimizer = load_file(ckpt.parent / "training_state" / "optimizer_state.safetensors")
    assert {float(v) for k, v in optimizer.items() if k.endswith("step")} == {float(steps)}
    assert json.loads((ckpt / "train_config.json").read_text())["steps"] == steps
    # every crash-recovery checkpoint is gone; `last` is the final one
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [f"{steps:06d}", "last"]
    assert last.resolve() == ckpt.parent.resolve()

    from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy

    policy = FlowDiTPolicy.from_pretrained(ckpt)
    assert policy.config.model_preset == "tiny"
    assert all(torch.isfinite(p).all() for p in policy.parameters())
    assert _zero_initialised_read_out(policy).abs().sum() > 0  # trained

    # A finished run is returned as it is: no lerobot-train, the log untouched.
    before = (log.read_text(), log.stat().st_mtime_ns)
    start = time.perf_counter()
    assert subprocs.train_resumable(run, steps, fresh, log, 2, "flowdit") == ckpt
    assert time.perf_counter() - start < 1.0
    assert (log.read_text(), log.stat().st_mtime_ns) == before


# --------------------------------------------------------------------------- 2. report.evaluate


def test_evaluate_runs_lerobot_eval_and_summarises_its_episode_records(tiny_backbones, tmp_path):
    ckpt = save_tiny_checkpoint(tiny_backbones, tmp_path / "ckpt")
    episode_length = 6
    run = EvalRun("tiny_closed", ckpt, policy_args={"closed_loop": True},
                  env_args={"suite": "straight_line", "episode_length": episode_length})
    out = tmp_path / "out"
    result = report.evaluate(run, out, 1, None, "cpu")

    eval_dir = out / "evals" / "tiny_closed"
    log = (out / "logs" / "eval_tiny_closed.log").read_text()
    assert "End of eval" in log and "'closed_loop': True" in log  # the switch reached lerobot-eval lowercased
    info = json.loads((eval_dir / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and [t["task_id"] for t in info["per_task"]] == [0]
    records = load_records(eval_dir)
    assert len(records) == 1
    (record,) = records
    assert record["task_id"] == "g1_val_straight_line_000" and record["suite"] == "straight_line"
    assert (record["embodiment"], record["split"]) == ("g1", "val")
    _assert_finite_record(record, episode_length)
    assert info["overall"]["pc_success"] == 100.0 * record["success"]
    # the summary `evaluate` returns is the one episode's numbers
    assert result["n_episodes"] == 1 and result["SR"] == 100.0 * record["success"]
    assert result["ATE_m"] == pytest.approx(record["ate"]) and result["DA"] == pytest.approx(100.0 * record["da"])
    assert result["SPL"] == pytest.approx(record["spl"]) and result["nDTW"] == pytest.approx(record["ndtw"])
    saved = json.loads((eval_dir / REPORT_FILE).read_text())
    assert saved["n_records"] == 1 and saved["per_suite"]["g1/all"] == result

    # A finished evaluation is reused: no second lerobot-eval, the same numbers.
    mtime = (out / "logs" / "eval_tiny_closed.log").stat().st_mtime_ns
    start = time.perf_counter()
    assert report.evaluate(run, out, 1, None, "cpu") == result
    assert time.perf_counter() - start < 5.0
    assert (out / "logs" / "eval_tiny_closed.log").stat().st_mtime_ns == mtime and len(load_records(eval_dir)) == 1


# --------------------------------------------------------------------------- 3. benchmarks/learning_curve.py main()


class _ShortEvalRun(EvalRun):
    """An EvalRun on one category with a few control steps: learning_curve has no flag for either."""

    def args(self, *a, **k) -> list[str]:
        return [*super().args(*a, **k), "--env.suite=straight_line", "--env.episode_length=5"]


def test_learning_curve_main_trains_evaluates_and_tables_a_point(toy_dataset, tiny_backbones, tmp_path,
                                                                  monkeypatch):
    from benchmarks import learning_curve

    repo_id, root = toy_dataset
    data = tmp_path / "toy_curve"
    shutil.copytree(root, data)
    # the sidecar the sim datasets carry: the curve trains on its train split only
    (data / "meta" / "action_agent.json").write_text(json.dumps({"splits": {"train": [0, 2], "val": [1]}}))
    # main() evaluates every task of both splits for whole episodes; these are module settings, not fakes:
    # lerobot-train and lerobot-eval still run for real.
    monkeypatch.setattr(learning_curve, "ALL_TASKS", 1)
    monkeypatch.setattr(learning_curve, "SPLITS", ("val",))
    monkeypatch.setattr(learning_curve, "EvalRun", _ShortEvalRun)
    out = tmp_path / "curve"
    argv = ["--dataset", str(data), "--out", str(out), "--budgets", "4", "--batch-size", "2", "--save-every", "1",
            "--baselines", "", "--backbones", str(Path(tiny_backbones[0]).parent), "--parallel-evals", "2",
            "--", "--policy.model_preset=tiny", "--policy.flow_image_size=32", "--num_workers=0"]
    assert learning_curve.main(argv) == 0

    results = json.loads((out / "curve.json").read_text())
    assert results["batch_size"] == 2 and results["eval_precision"] == "fp32"
    (point,) = results["points"]
    ckpt = out.resolve() / "runs" / "toy_curve" / "4" / "checkpoints" / "000002" / "pretrained_model"
    assert {k: point[k] for k in ("dataset", "policy", "samples", "checkpoint")} == {
        "dataset": "toy_curve", "policy": "flowdit", "samples": 4, "checkpoint": str(ckpt)}
    # 4 samples of batch 2: a 2-step run on the train split, its crash-recovery checkpoint removed
    train_cfg = json.loads((ckpt / "train_config.json").read_text())
    assert (train_cfg["steps"], train_cfg["batch_size"], train_cfg["dataset"]["episodes"]) == (2, 2, [0, 2])
    assert train_cfg["policy"]["model_preset"] == "tiny"
    assert sorted(p.name for p in ckpt.parents[1].iterdir()) == ["000002", "last"]
    assert set(point["eval"]) == {"val/open", "val/closed"}
    md = (out / "curve.md").read_text()
    for key, suites in point["eval"].items():
        mode = key.split("/")[1]
        total = suites["g1/all"]
        assert total["n_episodes"] == 1 and set(suites) == {"g1/all", "g1/straight_line"}
        for metric in ("SR", "DA", "ATE_m", "SPL", "nDTW", "collision_rate"):
            assert math.isfinite(total[metric]), (key, metric, total)
        assert total["SR"] in (0.0, 100.0)
        (record,) = load_records(out / "evals" / f"toy_curve_2_val_{mode}")
        _assert_finite_record(record, 5)
        assert total["SR"] == 100.0 * record["success"] and total["ATE_m"] == pytest.approx(record["ate"])
        eval_log = (out / "logs" / f"eval_toy_curve_2_val_{mode}.log").read_text()
        assert f"'closed_loop': {mode == 'closed'}" in eval_log and "'use_amp': False" in eval_log
        assert (f"| toy_curve | flowdit | 4 | expert | val | {mode} | {total['SR']:.1f} | {total['DA']:.1f} | "
                f"{total['ATE_m']:.3f} |") in md
    assert (out / "curve.png").read_bytes()[:4] == b"\x89PNG"

    # A rerun finds everything done: no training, no evaluation, the same point.
    logs = {p: p.stat().st_mtime_ns for p in (out / "logs").iterdir()}
    assert learning_curve.main(argv) == 0
    assert json.loads((out / "curve.json").read_text())["points"] == results["points"]
    assert {p: p.stat().st_mtime_ns for p in (out / "logs").iterdir()} == logs


# --------------------------------------------------------------------------- 4. lerobot-eval on Stage I references


def _run(cmd: list[str], timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)


def _suite_clip(suite: Path, task_id: str) -> np.ndarray:
    """The clip `action-agent suite` wrote for `task_id`, at the env's rate and size."""
    from stage1_agent.generators.frames import fit_image
    from stage1_agent.video_io import read_mp4, resample

    folder = suite / "tasks" / task_id
    frames, fps = read_mp4(folder / json.loads((folder / "report.json").read_text())["video"])
    return np.stack([fit_image(f, schema.IMAGE_SIZE, schema.IMAGE_SIZE) for f in resample(frames, fps, schema.FPS)])


def _references(cfg) -> dict[int, tuple[int, np.ndarray]]:
    """{task index: (reference length, padded reference video)} of the envs `cfg` makes, as lerobot-eval makes
    them (`create_envs`, one env per task) and sees them (the first observation)."""
    out = {}
    for idx, venv in cfg.create_envs(1)["straight_line"].items():
        obs, _ = venv.reset(seed=0)
        out[idx] = int(obs[schema.ENV_REFERENCE_LENGTH][0, 0]), obs[schema.ENV_REFERENCE_VIDEO][0]
        venv.close()
    return out


@pytest.mark.slow  # ~2.5 min here: the suite alone takes ~1.5 min (see sim_task_by_id) and lerobot-eval ~35 s
def test_lerobot_eval_on_the_goal_videos_of_a_real_stage1_suite(tiny_backbones, tmp_path):
    from actionnav.envs.configuration import ActionNavEnvConfig

    # Stage I on two G1 val tasks: the sim generator, one iteration each, written as a goal-video dataset.
    ids = ["g1_val_straight_line_000", "g1_val_straight_line_001"]
    tasks = tmp_path / "tasks.jsonl"
    tasks.write_text("".join(json.dumps({"sim_task": t}) + "\n" for t in ids))
    suite = tmp_path / "suite"
    proc = _run([str(BIN / "action-agent"), "suite", "--tasks", str(tasks), "--generator", "sim", "--k-max", "1",
                 "--no-memory", "--out", str(suite), "--quiet"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    dataset = suite / "dataset"
    assert summary["tasks"] == 2 and summary["backend_failed"] == [] and summary["dataset"] == str(dataset)
    sidecar = json.loads((dataset / schema.SIDECAR_FILE).read_text())
    assert [e["task_id"] for e in sidecar["episodes"]] == ids
    clips = {t: _suite_clip(suite, t) for t in ids}
    assert [e["length"] for e in sidecar["episodes"]] == [len(clips[t]) for t in ids]

    ckpt = save_tiny_checkpoint(tiny_backbones, tmp_path / "ckpt")
    out, episode_length, reference_frames = tmp_path / "eval", 4, 200
    proc = _run([str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--policy.device=cpu", "--env.type=actionnav",
                 f"--env.reference_dataset={dataset}", "--env.embodiment=g1", "--env.split=val",
                 "--env.suite=straight_line", "--env.task_ids=[0,1]", f"--env.episode_length={episode_length}",
                 f"--env.reference_frames={reference_frames}", "--eval.n_episodes=1", "--eval.batch_size=1",
                 f"--env.metrics_dir={out}", f"--output_dir={out}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"'reference_dataset': '{dataset}'" in proc.stdout + proc.stderr  # the env config lerobot-eval parsed
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
    assert sorted(t["task_id"] for t in info["per_task"]) == [0, 1]
    assert all(len(t["metrics"]["successes"]) == 1 for t in info["per_task"])
    records = load_records(out)
    assert sorted(r["task_id"] for r in records) == ids
    for record in records:
        _assert_finite_record(record, episode_length)

    # The envs those flags make: each task's reference is its suite clip, whole (not cut to the episode, padded
    # with its last frame), not the expert's rehearsal; a task the suite did not imagine has none.
    flags = dict(split="val", suite="straight_line", task_ids=[0, 1], episode_length=episode_length,
                 reference_frames=reference_frames)
    stage1 = _references(ActionNavEnvConfig(reference_dataset=str(dataset), **flags))
    rehearsal = _references(ActionNavEnvConfig(**flags))
    for idx, task_id in enumerate(ids):
        (n, video), clip = stage1[idx], clips[task_id]
        assert n == len(clip) and video.shape == (reference_frames, schema.IMAGE_SIZE, schema.IMAGE_SIZE, 3)
        assert (video[n:] == video[n - 1]).all()
        error = np.abs(video[:n].astype(np.float32) - clip).mean()  # one more video encoding apart
        m = min(rehearsal[idx][0], n)
        rehearsal_error = np.abs(rehearsal[idx][1][:m].astype(np.float32) - clip[:m]).mean()
        assert error < 4.0 and error < rehearsal_error / 2, (error, rehearsal_error)
    with pytest.raises(KeyError, match="'g1_val_straight_line_002' has no episode in the reference dataset"):
        _references(ActionNavEnvConfig(reference_dataset=str(dataset), **{**flags, "task_ids": [2]}))
