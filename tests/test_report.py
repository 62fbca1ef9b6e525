"""`action-agent report`: which lerobot-eval runs it makes, the tables it writes, the baselines it trains."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_policy_flowdit import report
from lerobot_policy_flowdit.report import ABLATION, EvalRun


def test_eval_run_args_lowercase_switches_and_use_stage1_references_only_where_they_exist(tmp_path):
    run = EvalRun("x", Path("/ckpt"), policy_args={"closed_loop": True, "use_goal_flow": False})
    args = run.args(tmp_path, 2, "/goal_videos", "cpu")
    assert "--policy.closed_loop=true" in args and "--policy.use_goal_flow=false" in args
    assert "--env.task_ids=[0, 1]" in args and "--env.reference_dataset=/goal_videos" in args
    held_out = EvalRun("y", Path("/ckpt"), split="test").args(tmp_path, 2, "/goal_videos", "cpu")
    drone = EvalRun("z", Path("/ckpt"), embodiment="drone").args(tmp_path, 2, "/goal_videos", "cpu")
    assert not any(a.startswith("--env.reference_dataset") for a in held_out + drone)


def _fake_baseline(root):
    """A stand-in for a trained baseline checkpoint: its config names the window cameras it reads."""
    def train(kind, policy, out, device):
        ckpt = root / kind
        ckpt.mkdir(exist_ok=True)
        (ckpt / "config.json").write_text(json.dumps({"input_features": {
            "observation.images.front": {}, "observation.images.reference": {},
            "observation.images.reference_plus2": {}, "observation.images.reference_plus4": {}}}))
        return ckpt
    return train


def test_report_runs_every_table_and_writes_markdown_json_and_plot(tmp_path, monkeypatch):
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "config.json").write_text("{}")
    runs: list[EvalRun] = []

    def fake_evaluate(run, out, tasks, refs, device):
        runs.append(run)
        sr = 10.0 * len(runs)  # distinct numbers per run, so the tables can be checked row by row
        return {"SR": sr, "ATE_m": 1.0 / len(runs), "DA": 50.0 + len(runs), "n_episodes": 4 * tasks}

    monkeypatch.setattr(report, "evaluate", fake_evaluate)
    monkeypatch.setattr(report, "train_baseline", _fake_baseline(tmp_path))
    out = report.run_report(ckpt, tmp_path / "out", tasks_per_category=2, mode="closed")
    names = [r.name for r in runs]
    assert names[:4] == ["flowdit_val_open", "flowdit_val_closed", "flowdit_test_open", "flowdit_test_closed"]
    ablations = {r.name: r.policy_args for r in runs if r.name.startswith("ablation_")}
    assert len(ablations) == len(ABLATION) - 1  # "Full FlowDiT" reuses the closed-loop val run
    assert ablations["ablation_vision_only_closed"] == {"closed_loop": True, "use_goal_flow": False, "use_language": False}
    baselines = [r for r in runs if r.name.startswith("baseline_")]
    assert [r.policy for r in baselines] == [tmp_path / "diffusion", tmp_path / "multi_task_dit"]
    for r in baselines:  # no world pose; the reference cameras they were trained with, aligned from the pixels
        args = r.args(tmp_path, 2, None, "cpu")
        assert {"--env.expose_pose=false", "--env.reference_window=[2, 4]", "--env.reference_alignment=thumbnail"} <= set(args)
    assert not any(r.env_args for r in runs if not r.name.startswith("baseline_"))
    assert {r.embodiment for r in runs if r.name.startswith("embodiment_")} == {"drone", "wheeled"}
    results = out["results"]
    assert results["ablation"]["Full FlowDiT"] == results["modes"]["val/closed"]
    assert results["embodiments"]["g1"] == results["baselines"]["flowdit (closed loop)"] == results["modes"]["val/closed"]
    md = (tmp_path / "out" / "report.md").read_text()
    for title in ("Open vs closed loop", "Modality ablation", "Baselines", "Per embodiment"):
        assert title in md
    val_open = results["modes"]["val/open"]
    assert "| split | mode | SR (%) | ATE (m) | DA (%) | episodes |\n|---|---|---|---|---|---|\n" in md
    assert f"| val | open | {val_open['SR']:.1f} | {val_open['ATE_m']:.3f} | {val_open['DA']:.1f} | 8 |" in md
    assert json.loads((tmp_path / "out" / "report.json").read_text())["results"] == results
    assert (tmp_path / "out" / "report.png").stat().st_size > 1000


def test_report_rejects_what_is_not_a_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="pretrained_model"):
        report.run_report(tmp_path, tmp_path / "out")


def test_unknown_baseline_is_named(tmp_path):
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "train_config.json").write_text(json.dumps({"dataset": {"repo_id": "a", "root": "b", "episodes": None},
                                                        "steps": 2, "batch_size": 2}))
    (ckpt / "config.json").write_text(json.dumps({"text_encoder": "x", "hidden_dim": 64, "n_layers": 2, "n_heads": 2}))
    with pytest.raises(ValueError, match="act"):
        report.train_baseline("act", ckpt, tmp_path / "out", "cpu")


def _stub_checkpoint(tmp_path: Path) -> Path:
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "config.json").write_text("{}")
    return ckpt


def _record_runs(monkeypatch) -> list[EvalRun]:
    """Stand in for lerobot-eval: every run is recorded, its SR is its position in the list."""
    runs: list[EvalRun] = []
    monkeypatch.setattr(report, "evaluate", lambda run, *a: runs.append(run) or {
        "SR": float(len(runs)), "ATE_m": 1.0, "DA": 50.0, "n_episodes": 4})
    return runs


def test_mode_open_runs_the_ablation_and_embodiments_open(tmp_path, monkeypatch):
    ckpt = _stub_checkpoint(tmp_path)
    runs = _record_runs(monkeypatch)
    out = report.run_report(ckpt, tmp_path / "out", baselines=())
    late = [r for r in runs if not r.name.startswith("flowdit_")]
    assert late and all(r.name.endswith("_open") and r.policy_args["closed_loop"] is False for r in late)
    assert out["meta"]["mode"] == "open" and "flowdit (open loop)" not in out["results"].get("baselines", {})


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["diffusion", "multi_task_dit"])
def test_baselines_train_with_lerobot_train_on_the_flowdit_data(kind, tiny_backbones, toy_dataset, tmp_path):
    repo_id, root = toy_dataset
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "train_config.json").write_text(json.dumps(
        {"dataset": {"repo_id": repo_id, "root": str(root), "episodes": [0, 1]}, "steps": 2, "batch_size": 2}))
    (ckpt / "config.json").write_text(json.dumps(
        {"text_encoder": str(tiny_backbones[1]), "hidden_dim": 64, "n_layers": 2, "n_heads": 2}))
    trained = report.train_baseline(kind, ckpt, tmp_path / "out", "cpu")
    config = json.loads((trained / "config.json").read_text())
    assert config["type"] == kind and config["n_obs_steps"] == 2
    assert {f"observation.images.reference_plus{k}" for k in (2, 4, 6, 8)} <= set(config["input_features"])
    assert report.baseline_env(trained)["reference_window"] == "[2, 4, 6, 8]"  # what its evaluation must give it
    assert (trained / "model.safetensors").exists()
    # the fit check replays its own training frames through its pre-processor and select_action
    from benchmarks.fit_check import fit_row

    row = fit_row(trained, kind, tmp_path / "fit", episodes=1, tasks_per_category=0, device="cpu")
    assert row["episodes"] == [0] and row["type"] == kind and "train_scenes" not in row
    assert all(np.isfinite(row["teacher_forced"][n]["mae"]) for n in ("x.vel", "y.vel", "theta.vel"))


def test_gap_table_runs_flowdit_and_the_replay_under_each_gap(tmp_path, monkeypatch):
    ckpt = _stub_checkpoint(tmp_path)
    runs = _record_runs(monkeypatch)
    monkeypatch.setattr(report, "train_baseline", _fake_baseline(tmp_path))
    out = report.run_report(ckpt, tmp_path / "out", tables=("gaps",), gaps=("none", "offset"), gap_splits=("val",),
                            reference_dataset="/goal_videos", baselines=("diffusion",))
    assert [r.name for r in runs] == ["flowdit_val_open", "flowdit_val_closed", "gap_val_none_replay", "baseline_diffusion",
                                      "gap_val_offset_open", "gap_val_offset_closed", "gap_val_offset_replay",
                                      "gap_val_offset_diffusion"]
    offset = runs[4].args(tmp_path, 2, "/goal_videos", "cpu")
    assert "--env.reference_gap=offset" in offset and not any("reference_dataset" in a for a in offset)
    replay = runs[6]
    assert replay.policy == tmp_path / "out" / "replay_expert" and (replay.policy / "config.json").exists()
    assert replay.env_args == {"reference_gap": "offset", "expose_expert_action": True}
    assert runs[7].policy == tmp_path / "diffusion" and runs[7].env_args == {
        "reference_gap": "offset", "expose_pose": False, "reference_window": "[2, 4]", "reference_alignment": "thumbnail"}
    assert set(out["results"]) == {"gaps"}
    md = (tmp_path / "out" / "report.md").read_text()
    assert "| split | policy | none | offset |" in md
    assert "| val | FlowDiT closed loop | 2.0 | 6.0 |" in md and "| val | blind replay (nav_replay expert) | 3.0 | 7.0 |" in md
    assert "| val | LeRobot diffusion | 4.0 | 8.0 |" in md
    runs.clear()
    report.run_report(ckpt, tmp_path / "out3", tables=("gaps",), gaps=("all",), baselines=(), gap_modes=("closed",))
    assert [r.name for r in runs] == ["gap_val_all_closed"]
    names = ["flowdit_test_closed", "flowdit_val_closed", "gap_test_offset_closed", "gap_val_offset_closed"]
    monkeypatch.setattr(report, "evaluate", lambda run, *a: {  # two processes at a time: each row is its own run's
        "SR": float(names.index(run.name)), "ATE_m": 1.0, "DA": 50.0, "n_episodes": 4})
    both = report.run_report(ckpt, tmp_path / "out4", tables=("gaps",), gaps=("none", "offset"), baselines=(),
                             gap_splits=("val", "test"), gap_modes=("closed",), parallel=2)["results"]["gaps"]
    assert {k: v["SR"] for k, v in both.items()} == {"val/none/closed": 1.0, "val/offset/closed": 3.0,
                                                     "test/none/closed": 0.0, "test/offset/closed": 2.0}
    with pytest.raises(ValueError, match="gap modes"):
        report.run_report(ckpt, tmp_path / "out", tables=("gaps",), gap_modes=("blind",))
    with pytest.raises(ValueError, match="unknown tables"):
        report.run_report(ckpt, tmp_path / "out", tables=("gapz",))
    with pytest.raises(ValueError, match="choose one of"):
        report.run_report(ckpt, tmp_path / "out2", tables=("gaps",), gaps=("fog",))


def test_baselines_read_flowdits_window_ahead():
    assert report.baseline_window({"reference_offsets": [-2, 0, 2, 4, 6, 8]}) == (2, 4, 6, 8)
    assert report.baseline_window({}) == (2, 4, 6, 8)


def test_baselines_get_two_observation_steps_ddim_and_a_trainable_random_encoder():
    flowdit = {"text_encoder": "/enc/text", "hidden_dim": 64, "n_layers": 2, "n_heads": 2}
    for kind in ("diffusion", "multi_task_dit"):
        args = report.baseline_args(kind, flowdit, "/enc/vision")
        assert {"--policy.n_obs_steps=2", "--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10",
                f"--policy.type={kind}", "--policy.optimizer_lr=1e-4"} <= set(args)
    mtdit = report.baseline_args("multi_task_dit", flowdit, "/enc/vision")
    assert "--policy.vision_encoder_lr_multiplier=1.0" in mtdit and "--policy.vision_encoder_name=/enc/vision" in mtdit
    real = report.baseline_args("multi_task_dit", flowdit)  # the real CLIP keeps its documented rates
    assert not any("lr" in a for a in real) and "--policy.text_encoder_name=openai/clip-vit-base-patch16" in real


def test_mechanism_table_switches_one_closed_loop_part_off_at_a_time(tmp_path, monkeypatch):
    ckpt = _stub_checkpoint(tmp_path)
    runs = _record_runs(monkeypatch)
    out = report.run_report(ckpt, tmp_path / "out", tables=("mechanisms",), mechanism_gaps=("none", "all"))
    names = [r.name for r in runs]
    assert names[0] == "flowdit_val_closed" and names[5] == "gap_val_all_closed"  # shared with the other tables
    assert all(r.policy_args["closed_loop"] is True for r in runs)
    by_name = {r.name: r for r in runs}
    assert by_name["mechanism_all_servo_off"].policy_args == {"closed_loop": True, "servo_gain": 0.0}
    assert by_name["mechanism_all_servo_off"].env_args == {"reference_gap": "all"}
    assert by_name["mechanism_none_registration_off"].policy_args["use_registration"] is False
    assert by_name["mechanism_none_tracker_off"].env_args == {}
    md = (tmp_path / "out" / "report.md").read_text()
    assert "| variant | gap none | gap all |" in md and "| Tracker off (clock) | 3.0 | 8.0 |" in md
    assert set(out["results"]) == {"mechanisms"}
