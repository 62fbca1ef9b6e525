"""The fit check: which data a checkpoint trained on, what it says when that is missing, and its table."""

from __future__ import annotations

import json

import pytest

from benchmarks.fit_check import format_table, main, training_data


def test_the_training_episodes_come_from_the_checkpoints_own_train_config(toy_dataset, tmp_path):
    repo_id, root = toy_dataset
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "train_config.json").write_text(json.dumps({"dataset": {"repo_id": repo_id, "root": str(root), "episodes": [1, 0]}}))
    assert training_data(ckpt) == (repo_id, root, [1, 0])
    (ckpt / "train_config.json").write_text(json.dumps({"dataset": {"repo_id": repo_id, "root": str(root), "episodes": None}}))
    total = json.loads((root / "meta" / "info.json").read_text())["total_episodes"]
    assert training_data(ckpt)[2] == list(range(total))  # no list: it trained on every episode
    (ckpt / "train_config.json").write_text(json.dumps({"dataset": {"repo_id": repo_id, "root": str(tmp_path / "gone")}}))
    with pytest.raises(SystemExit, match="not there any more"):
        training_data(ckpt)


def test_bad_checkpoints_and_counts_are_named(tmp_path):
    with pytest.raises(SystemExit, match="no train_config.json"):
        training_data(tmp_path)
    with pytest.raises(SystemExit, match="not a saved policy"):
        main(["--policy", str(tmp_path), "--tasks-per-category", "0", "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="--episodes must be at least 1"):
        main(["--policy", str(tmp_path), "--episodes", "0", "--out", str(tmp_path / "o")])


def test_the_table_has_one_row_per_policy_and_dashes_without_an_evaluation():
    stats = {n: {"corr": 0.9, "slope": 0.8, "mae": 0.05} for n in ("x.vel", "y.vel", "theta.vel")}
    rows = [{"policy": "flowdit", "type": "flowdit", "episodes": [0, 1], "teacher_forced": stats,
             "train_scenes": {"SR": 80.0, "DA": 90.0, "collision_rate": 10.0, "n_episodes": 50}},
            {"policy": "diffusion", "type": "diffusion", "episodes": [0], "teacher_forced": stats}]
    lines = format_table(rows).splitlines()
    assert len(lines) == 4 and "0.90 / 0.80 / 0.050" in lines[2]
    assert lines[2].endswith("| 80.0 | 90.0 | 10 | 50 |") and lines[3].endswith("| - | - | - | - |")
