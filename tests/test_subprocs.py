"""Subprocess helpers: resumable lerobot-train runs (reused, resumed, restarted) and child thread limits."""

import json
import os
import subprocess
import sys

from lerobot_policy_flowdit import report, subprocs


def _save(run, *names, steps=4):
    for name in names:
        ckpt = run / "checkpoints" / name / "pretrained_model"
        ckpt.mkdir(parents=True, exist_ok=True)
        (ckpt / "model.safetensors").write_bytes(b"w")
        (ckpt / "train_config.json").write_text(json.dumps({"steps": steps}))


def test_train_resumable_trains_resumes_and_reuses(tmp_path, monkeypatch):
    calls, appends = [], []
    run = tmp_path / "run"

    def fake(cmd, log, append=False):  # lerobot-train: saves every 2 steps of 4, then `last`
        calls.append(cmd)
        appends.append(append)
        _save(run, "000002", "000004", "last")
        return 0.0

    monkeypatch.setattr(subprocs, "run_logged", fake)
    (run / "stale").mkdir(parents=True)  # died before its first checkpoint
    ckpt = subprocs.train_resumable(run, 4, ["--policy.type=flowdit"], tmp_path / "log", 2, "flowdit")
    assert ckpt == run / "checkpoints" / "000004" / "pretrained_model"
    assert calls[0][1:] == ["--policy.type=flowdit", "--steps=4", "--save_freq=2", f"--output_dir={run}"]
    assert not (run / "stale").exists() and not (run / "checkpoints" / "000002").exists()

    assert subprocs.train_resumable(run, 4, [], tmp_path / "log", 2, "flowdit") == ckpt and len(calls) == 1

    run = tmp_path / "interrupted"
    _save(run, "000002", "last")
    subprocs.train_resumable(run, 4, ["--policy.type=flowdit"], tmp_path / "log", 2, "flowdit")
    assert calls[1][1:] == [f"--config_path={run / 'checkpoints/last/pretrained_model/train_config.json'}",
                            "--resume=true"]
    assert appends == [False, True]  # the resumed run's log follows the one of the run that died

    run = tmp_path / "other_steps"  # the folder of a run for another step count: started again, not resumed
    _save(run, "000002", "last", steps=8)
    subprocs.train_resumable(run, 4, ["--policy.type=flowdit"], tmp_path / "log", 2, "flowdit")
    assert calls[2][1:] == ["--policy.type=flowdit", "--steps=4", "--save_freq=2", f"--output_dir={run}"]


def test_a_baseline_is_never_reused_for_other_steps(tmp_path, monkeypatch):
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "train_config.json").write_text(json.dumps({"dataset": {"repo_id": "a", "root": "b", "episodes": [0]},
                                                        "steps": 4, "batch_size": 2}))
    (ckpt / "config.json").write_text(json.dumps({"text_encoder": "x", "hidden_dim": 64, "n_layers": 2, "n_heads": 2}))
    out = tmp_path / "out"
    view = out / "baselines" / "b_window_2_4_6_8"  # the baselines' view of the data, already built
    (view / "meta").mkdir(parents=True)
    (view / "meta" / "info.json").write_text("{}")
    version = f"diffusion_v{report.BASELINE_VERSION}"
    _save(out / "baselines" / f"{version}_2", "000002")  # the same kind, trained for fewer steps
    runs = []
    monkeypatch.setattr(report, "train_resumable", lambda run, steps, fresh, log, every, label: runs.append(
        (run.name, steps, every, fresh)) or run)
    report.train_baseline("diffusion", ckpt, out, "cpu", save_every=3)
    assert runs[0][:3] == (f"{version}_4", 4, 3) and "--policy.type=diffusion" in runs[0][3]
    assert f"--dataset.root={view}" in runs[0][3]


def test_thread_limit_sets_the_children_threads_and_restores(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    with subprocs.thread_limit("1"):
        out = subprocess.run([sys.executable, "-c", "import os; print(os.environ['OMP_NUM_THREADS'], "
                              "os.environ['MKL_NUM_THREADS'])"], capture_output=True, text=True, check=True)
        assert out.stdout.split() == ["1", "1"]
    assert os.environ["OMP_NUM_THREADS"] == "2" and "MKL_NUM_THREADS" not in os.environ


def test_children_share_the_cores_but_never_take_more_threads_than_the_caller_allowed(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert [subprocs.cores_each(n) for n in (1, 2, 3, 16)] == ["8", "4", "2", "1"]
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # a job started beside others
    assert subprocs.cores_each(1) == "1"
    monkeypatch.setenv("OMP_NUM_THREADS", "6")
    assert subprocs.cores_each(1) == "6" and subprocs.cores_each(2) == "4"
    monkeypatch.setenv("OMP_NUM_THREADS", "lots")  # not a count: the share
    assert subprocs.cores_each(2) == "4"
