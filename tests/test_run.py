"""`action-agent run`: photo -> Stage I video -> FlowDiT commands (and a sim task executed in MuJoCo)."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
import torch

from lerobot_policy_flowdit.cli import main
from tests.helpers import save_tiny_checkpoint


@pytest.fixture(scope="module")
def checkpoint(tiny_backbones, tmp_path_factory):
    return save_tiny_checkpoint(tiny_backbones, tmp_path_factory.mktemp("ckpt") / "pretrained_model")


def test_run_on_a_photo_writes_commands_and_report(checkpoint, tmp_path):
    from stage1_agent.synthetic import render_room

    image = tmp_path / "room.png"
    cv2.imwrite(str(image), cv2.cvtColor(render_room(3), cv2.COLOR_RGB2BGR))
    out = tmp_path / "run"
    rc = main(["run", "--instruction", "walk forward and turn left", "--image", str(image), "--embodiment", "g1",
               "--policy", str(checkpoint), "--out", str(out), "--generator", "egomotion", "--allow-unvalidated"])
    assert rc == 0
    summary = json.loads((out / "run.json").read_text())
    rows = list(csv.DictReader((out / "commands.csv").open()))
    assert len(rows) == summary["commands"] > 5
    values = np.array([[float(r["x.vel"]), float(r["y.vel"]), float(r["theta.vel"])] for r in rows])
    assert np.isfinite(values).all() and np.abs(values).max() <= 1.0
    assert float(rows[1]["t_s"]) == pytest.approx(0.1)  # 10 Hz control rate
    assert (out / "stage1").is_dir() and "scores" in summary["stage1"]


def test_run_checks_the_policy_before_imagining(checkpoint, tmp_path, capsys):
    import shutil

    other = tmp_path / "diffusion"
    shutil.copytree(checkpoint, other)
    config = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps({**config, "type": "diffusion"}))
    bare = tmp_path / "bare"
    shutil.copytree(checkpoint, bare)
    (bare / "policy_postprocessor.json").unlink()
    from safetensors.torch import load_file, save_file

    weightless, cut, nan = tmp_path / "weightless", tmp_path / "cut", tmp_path / "nan"
    for folder in (weightless, cut, nan):
        shutil.copytree(checkpoint, folder)
    (weightless / "model.safetensors").unlink()
    data = (checkpoint / "model.safetensors").read_bytes()
    (cut / "model.safetensors").write_bytes(data[: len(data) // 2])
    weights = load_file(nan / "model.safetensors")
    name = sorted(weights)[0]
    weights[name] = torch.full_like(weights[name], float("nan"))
    save_file(weights, nan / "model.safetensors")
    for policy, message in ((tmp_path / "nowhere", "no such folder"), (tmp_path, "no config.json"),
                            (other, "'diffusion' policy"), (bare, "lacks policy_postprocessor.json"),
                            (weightless, "lacks model.safetensors"), (cut, "truncated or damaged"),
                            (nan, f"weight {name} in model.safetensors is not finite")):
        with pytest.raises(SystemExit) as err:
            main(["run", "--task", "g1_val_straight_line_000", "--policy", str(policy), "--out", str(tmp_path / "o")])
        assert err.value.code == 2 and message in capsys.readouterr().err
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "text.png").write_text("not an image")
    photo = ["--instruction", "walk forward", "--embodiment", "g1"]
    for argv, message in ((["--task", "g1_val_straight_line_000", "--out", str(tmp_path / "a_file")], "is a file"),
                          (["--task", "g1_val_nowhere_000", "--out", str(tmp_path / "o")], "no sim task"),
                          ([*photo, "--image", str(tmp_path / "none.png"), "--out", str(tmp_path / "o")], "no such file"),
                          ([*photo, "--image", str(tmp_path / "text.png"), "--out", str(tmp_path / "o")], "not an image"),
                          (["--task", "g1_val_straight_line_000", "--image", str(tmp_path / "text.png"), "--out",
                            str(tmp_path / "o")], "drop --image"),
                          ([*photo[:2], "--out", str(tmp_path / "o")], "give --task TASK_ID"),
                          (["--task", "g1_val_straight_line_000", "--tau", "nan", "--out", str(tmp_path / "o")],
                           "tau (the pass threshold")):
        with pytest.raises(SystemExit) as err:
            main(["run", *argv, "--policy", str(checkpoint)])
        assert err.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing imagined


def test_run_on_a_sim_task_executes_and_records(checkpoint, tmp_path):
    from rerun.experimental import RrdReader

    from actionnav.envs.tasks import make_task_suite

    task = make_task_suite("g1", "val", category=None)[0]
    out = tmp_path / "sim_run"
    rc = main(["run", "--task", task.task_id, "--policy", str(checkpoint), "--out", str(out), "--closed-loop",
               "--generator", "sim", "--allow-unvalidated", "--max-steps", "25"])
    assert rc == 0
    summary = json.loads((out / "run.json").read_text())
    assert summary["execution"]["mode"] == "closed_loop"
    assert summary["stop_commands"] == 0 and summary["execution"]["nonfinite_stops"] == 0
    assert {"success", "collided"} <= set(summary["execution"])
    entities = {str(e) for e in RrdReader(str(out / "episode.rrd")).store().schema().entity_paths()}
    assert f"/episodes/{task.task_id}/map/expert_path" in entities
