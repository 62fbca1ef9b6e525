"""The learning-curve study's bookkeeping: points replace their own key, the table and the plot read them."""

import json

from benchmarks import learning_curve
from benchmarks.learning_curve import _add, _table, curve_series, plot_curve


def _summary(sr: float) -> dict:
    return {"SR": sr, "DA": 50.0 + sr / 2, "ATE_m": 1.0 - sr / 100, "collision_rate": 100.0 - sr}


def _point(samples: int, sr: float) -> dict:
    suites = {"g1/all": _summary(sr), "g1/turning": _summary(sr + 10)}
    return {"dataset": "g1_450", "policy": "flowdit", "samples": samples, "checkpoint": "ckpt",
            "eval": {f"{split}/{mode}": suites for split in ("val", "test") for mode in ("open", "closed")}}


def test_points_are_replaced_sorted_tabled_and_plotted(tmp_path):
    results = {"points": []}
    for samples, sr in ((12000, 30.0), (6000, 20.0), (12000, 40.0)):  # the rerun of 12k replaces the first
        _add(results, _point(samples, sr))
    assert [(p["samples"], p["eval"]["val/open"]["g1/all"]["SR"]) for p in results["points"]] == [(6000, 20.0), (12000, 40.0)]
    _add(results, {"dataset": "g1_450", "policy": "diffusion", "samples": 12000, "checkpoint": "b",
                   "eval": {f"{s}/policy": {"g1/all": _summary(0.0)} for s in ("val", "test")}})
    _add(results, {**_point(12000, 10.0), "references": "stage1"})  # beside the expert point, not over it
    table = _table(results).splitlines()
    assert len(table) == 2 + 3 * 4 + 2  # header, 3 FlowDiT points x 4 runs, the baseline's 2 splits
    assert "| g1_450 | flowdit | 12000 | expert | test | closed | 40.0 | 70.0 | 0.600 | 60 | turning 50 |" in table
    assert "| g1_450 | flowdit | 12000 | stage1 | val | open | 10.0 | 55.0 | 0.900 | 90 | turning 20 |" in table
    _add(results, {"dataset": "g1_450", "policy": "diffusion", "samples": 6000, "checkpoint": "b6",
                   "eval": {f"{s}/policy": {"g1/all": _summary(5.0)} for s in ("val", "test")}})
    lines = {name: (kind, xs, ys) for kind, name, xs, ys in curve_series(results, "val", "SR")}
    assert lines["diffusion (g1_450)"] == ("baseline", [6000, 12000], [5.0, 0.0])  # one line over its budgets
    assert lines["g1_450 closed (all)"] == ("closed", [6000, 12000], [20.0, 40.0])
    assert lines["g1_450 closed turning"] == ("suite", [6000, 12000], [30.0, 50.0])
    assert lines["g1_450 open, Stage I references"] == ("stage1", [12000], [10.0])
    assert "g1_450 closed turning" not in {n for _, n, _, _ in curve_series(results, "val", "DA")}
    plot_curve(results, tmp_path / "curve.png")
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"


def test_distill_study_starts_students_from_the_teacher_and_tables_the_sr_gap(tmp_path, monkeypatch):
    import json

    from benchmarks import distill_sampler

    teacher = tmp_path / "runs" / "g1_450" / "48000" / "checkpoints" / "last" / "pretrained_model"
    teacher.mkdir(parents=True)
    (teacher / "config.json").write_text(json.dumps({"num_inference_steps": 10, "vision_backbone": "v", "text_encoder": "t"}))
    (teacher / "train_config.json").write_text(json.dumps({"steps": 6000, "dataset": {"root": "/data/g1_450"}}))
    data = tmp_path / "g1_450"
    (data / "meta").mkdir(parents=True)
    (data / "meta" / "action_agent.json").write_text(json.dumps({"splits": {"train": [0, 1]}}))
    trained, evaluated = [], []

    def fake_train(study, run, steps, base_args, log, start):
        trained.append((run.name, steps, base_args, start))
        return run / "ckpt"

    def fake_eval(study, name, policy, modes, policy_args=None):
        evaluated.append(name)
        assert name.endswith("_int8") == ((policy_args or {}).get("inference_dtype") == "int8")
        sr = 60.0 if name == "g1_450_6000" else 57.0 if name.endswith("_int8") else 59.0
        return _point(0, sr)["eval"]

    monkeypatch.setattr(distill_sampler, "train_to", fake_train)
    monkeypatch.setattr(distill_sampler, "eval_checkpoint", fake_eval)
    assert distill_sampler.main(["--teacher", str(teacher), "--dataset", str(data), "--out", str(tmp_path / "o"),
                                 "--steps", "500", "--sampler-steps", "2,1", "--precisions", "float32,int8"]) == 0
    assert evaluated == ["g1_450_6000", "g1_450_6000_1step_500", "g1_450_6000_1step_500_int8",  # the curve's name first
                         "g1_450_6000_2step_500", "g1_450_6000_2step_500_int8"]
    name, steps, args, start = trained[0]
    assert (name, steps, start) == ("g1_450_6000_1step_500", 500, (f"--policy.path={teacher}",))
    assert {f"--policy.distill_teacher={teacher}", "--policy.num_inference_steps=1", "--policy.prediction_type=sample",
            "--policy.timestep_spacing=trailing", "--dataset.episodes=[0, 1]"} <= set(args)
    table = (tmp_path / "o" / "distill.md").read_text()
    assert "| 10-step DDIM (teacher) | 0 | val | open | 60.0 | +0.0 |" in table
    assert "| 1-step DDIM | 500 | test | closed | 59.0 | -1.0 |" in table
    assert "| 1-step DDIM, DiT int8 | 500 | val | open | 57.0 | -3.0 |" in table
    evaluated.clear()  # a later invocation for one student redoes only that one and keeps the others' rows
    assert distill_sampler.main(["--teacher", str(teacher), "--dataset", str(data), "--out", str(tmp_path / "o"),
                                 "--steps", "500", "--sampler-steps", "1", "--precisions", "int8"]) == 0
    assert evaluated == ["g1_450_6000", "g1_450_6000_1step_500_int8"]
    assert (tmp_path / "o" / "distill.md").read_text() == table


def test_stage1_references_are_imagined_per_split_and_reach_only_their_split(tmp_path, monkeypatch):
    from actionnav import schema

    study = learning_curve.Study(tmp_path, 8, 100, (), "cpu")
    calls = []

    def fake_suite(cmd, log):  # what `action-agent suite` leaves behind: task reports and the dataset sidecar
        out = tmp_path / "stage1" / cmd[cmd.index("--split") + 1]
        calls.append(cmd[1:])
        for i, passed in enumerate((True, False, True)):
            (out / "tasks" / f"t{i}").mkdir(parents=True)
            (out / "tasks" / f"t{i}" / "report.json").write_text(
                json.dumps({"task_id": f"t{i}", "passed": passed, "facts": {"success": i == 0, "min_clearance": 0.1 * i + 0.35}}))
        (out / "dataset" / schema.SIDECAR_FILE).parent.mkdir(parents=True)
        (out / "dataset" / schema.SIDECAR_FILE).write_text("{}")
        return 1.0

    monkeypatch.setattr(learning_curve, "run_logged", fake_suite)
    refs, stats = learning_curve.stage1_references(study)
    assert sorted(c[c.index("--split") + 1] for c in calls) == ["test", "val"]
    assert all(c[:3] == ["suite", "--sim-suite", "g1"] for c in calls)
    assert stats == {s: {"tasks": 3, "passed": 2, "reach_goal_in_sim": 1, "reaching": ["t0"], "clearance": {"t0": 0.35}}
                     for s in ("val", "test")}  # clearance: only of the references that reach the goal
    assert learning_curve.stage1_references(study)[0] == refs and len(calls) == 2  # finished splits are not redone

    seen = {}

    def fake_evaluate(run, out, tasks, reference_dataset, device):
        seen[run.name] = run.env_args.get("reference_dataset")
        eval_dir = out / "evals" / run.name
        eval_dir.mkdir(parents=True)
        (eval_dir / "actionnav_metrics.json").write_text(json.dumps({"per_suite": {"g1/all": _summary(50.0)}}))
        # the policy reaches t0 (whose reference reaches the goal) and t2 (whose reference does not); a run
        # stopped after two tasks had failed them both, and was run again into the same file
        stopped = [{"task_id": f"t{i}", "success": 0.0, "run_id": "a"} for i in range(2)]
        (eval_dir / "actionnav_episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in [
            *stopped, *({"task_id": f"t{i}", "success": float(i != 1), "run_id": "b"} for i in range(3))]))

    monkeypatch.setattr(learning_curve, "evaluate", fake_evaluate)
    evals = learning_curve.eval_checkpoint(study, "p", tmp_path / "ckpt", ("open", "closed"), references=refs)
    assert seen == {f"p_{s}_{m}": tmp_path / "stage1" / s / "dataset" for s in ("val", "test") for m in ("open", "closed")}
    by = learning_curve.split_by_reference(study, "p", stats)
    assert by["test/closed"] == {"reaching": [1, 1], "missing": [1, 2], "clear": [1, 1], "tight": [0, 0]}
    stats["val"]["clearance"]["t0"] = 0.05  # a route that scrapes past an obstacle counts as tight
    assert learning_curve.split_by_reference(study, "p", stats)["val/open"]["tight"] == [1, 1]
    point = {**_point(48000, 0.0), "references": "stage1", "stage1": stats, "by_reference": by, "eval": evals}
    rows = learning_curve._stage1_table({"points": [_point(48000, 40.0), point]}).splitlines()
    assert len(rows) == 2 + 4 and "| g1_450 | 48000 | val | open | 2 / 3 | 1 / 3 | 50.0 | 1 / 1 | 1 / 2 | 1 / 1 | 0 / 0 |" in rows
    del stats["val"]["clearance"]  # a study saved before references recorded their clearance: no split, no crash
    assert learning_curve.split_by_reference(study, "p", stats)["val/open"] == {"reaching": [1, 1], "missing": [1, 2]}
