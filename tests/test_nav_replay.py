"""The scripted reference policies through the real `lerobot-eval`: expert replay succeeds, random fails."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from actionnav.envs.report import load_records
from actionnav.nav_replay.__main__ import save_replay_checkpoint

LEROBOT_EVAL = Path(sys.executable).with_name("lerobot-eval")


@pytest.mark.parametrize(("mode", "expected"), [("expert", 1.0), ("random", 0.0)])
def test_lerobot_eval_bounds(mode, expected, tmp_path):
    ckpt = save_replay_checkpoint(tmp_path / mode, mode)
    out = tmp_path / "eval"
    cmd = [
        str(LEROBOT_EVAL), f"--policy.path={ckpt}", "--env.type=actionnav", "--env.embodiment=g1",
        "--env.split=val", "--env.suite=straight_line", "--env.task_ids=[0,1]", "--env.expose_expert_action=true",
        f"--env.metrics_dir={out}", "--eval.n_episodes=1", "--eval.batch_size=1",
        f"--output_dir={out}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "MUJOCO_GL": "egl"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    records = load_records(out)
    assert len(records) == 2
    assert [r["success"] for r in records] == [expected] * 2, json.dumps(records)[:500]


def test_lerobot_eval_under_a_reference_gap_replays_the_reference_and_records_it(tmp_path):
    ckpt = save_replay_checkpoint(tmp_path / "expert", "expert")
    out = tmp_path / "eval"
    cmd = [
        str(LEROBOT_EVAL), f"--policy.path={ckpt}", "--env.type=actionnav", "--env.embodiment=g1",
        "--env.split=val", "--env.suite=straight_line", "--env.task_ids=[0]", "--env.expose_expert_action=true",
        "--env.reference_gap=speed", "--env.reference_gap_seed=2",
        f"--env.metrics_dir={out}", "--eval.n_episodes=1", "--eval.batch_size=1", f"--output_dir={out}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "MUJOCO_GL": "egl"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    (record,) = load_records(out)
    assert record["reference_gap"] == "speed" and record["gap_speed"] in (0.7, 1.4)
    # The replayed commands are the gapped reference's: 1.4x ends sooner than the expert's route, 0.7x later.
    assert (record["gap_duration_ratio"] < 1) == (record["gap_speed"] > 1)
