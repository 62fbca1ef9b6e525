"""benchmarks/stage1_table.py names the world and the judge of every row from the run's own results."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import stage1_table  # noqa: E402


def _run(tmp_path: Path, name: str, generators: list[str], evaluator: str) -> Path:
    cell = {"pass": 50.0, "iterations": 2.5, "sim_pass": 30.0}
    results = {"config": {"generators": generators, "evaluator": evaluator}, "tasks": 50,
               "rows": {"single-shot": {"all": cell}, "agentic": {"all": cell}},
               "judge_vs_sim_success_all_candidates": {"tp": 3, "fp": 1, "fn": 0, "tn": 6},
               "video_only_judge_vs_sim_success_returned": {"tp": 1, "fp": 1, "fn": 0, "tn": 0}}
    run = tmp_path / name
    run.mkdir()
    (run / "results.json").write_text(json.dumps(results))
    return run


def _report(tasks: Path, name: str, passed: bool, facts: dict, history: list) -> None:
    (tasks / name).mkdir(parents=True)
    (tasks / name / "report.json").write_text(json.dumps({
        "task_id": f"g1_val_{name}", "category": name.rsplit("_", 1)[0], "passed": passed, "iterations": len(history),
        "facts": facts, "history": history}))


def test_rows_name_an_oracle_world_or_judge_and_the_honest_default(tmp_path, capsys):
    honest = _run(tmp_path, "honest", ["sim", "egomotion"], "metric")
    oracle = _run(tmp_path, "oracle", ["sim-oracle", "egomotion"], "metric-oracle")
    assert stage1_table.main([f"val={honest}", f"val={oracle}"]) == 0
    header, _, first, second = capsys.readouterr().out.strip().split("\n\n")[0].splitlines()
    assert header.count("|") == first.count("|") == second.count("|")
    assert "| val | I_0 only (`sim`) | `metric` | 50 | 50% | 50% | - | 2.50 | 30% | 90% (n=10) | 50% (n=2) |" == first
    assert "**oracle** (sim-oracle) | **oracle** (metric-oracle)" in second


def test_the_category_table_counts_truth_acceptance_and_every_candidate(tmp_path, capsys):
    run = _run(tmp_path, "honest", ["sim"], "metric")
    tasks = run / "agentic" / "tasks"

    def report(name, passed, truth, history):
        _report(tasks, name, passed, {"success": truth}, history)

    def cand(mean, ok, blocking=()):
        return {"mean": mean, "facts": {"success": ok}, "critique": {"blocking": list(blocking)}}

    explore = {"mean": None, "facts": {}, "critique": {}}
    report("turning_000", True, True, [explore, cand(90, True)])
    report("turning_001", True, False, [cand(95, False)])
    report("straight_line_000", False, True, [cand(97, True, ["target_unverified"])])
    assert stage1_table.main([f"val={run}"]) == 0
    lines = capsys.readouterr().out.strip().split("\n\n")[1].splitlines()
    rows = {line.split(" | ")[3]: line for line in lines[2:]}
    assert rows["turning"].endswith("| 2 | 50% | 100% | 50% | 1.50 | 50% | 100% | 50% (n=2) |")
    assert "| 0% | n/a | 1.00 | n/a | 0% | 0% (n=1) |" in rows["straight_line"]  # blocked: not accepted
    assert "| all | 3 |" in rows["all"]
    assert stage1_table.main(["--first", "1", f"val={run}"]) == 0  # only each category's task 000
    first = {line.split(" | ")[3]: line for line in capsys.readouterr().out.strip().split("\n\n")[1].splitlines()[2:]}
    assert "| turning | 1 | 100% |" in first["turning"] and "| all | 2 |" in first["all"]


def test_the_failure_table_says_how_returned_clips_miss(tmp_path, capsys):
    run = _run(tmp_path, "honest", ["sim"], "metric")
    tasks = run / "agentic" / "tasks"

    def report(name, passed, facts, history):
        _report(tasks, name, passed, facts, history)

    def cand(mean, ok, collided=False, short=None):
        return {"mean": mean, "facts": {"success": ok, "collided": collided},
                "critique": {"blocking": [], "measurements": {"plan_shortfall_m": short}}}

    report("obstacle_avoidance_000", True, {"success": False}, [cand(90, False, short=0.2)])  # accepted, ends outside
    report("obstacle_avoidance_001", False, {"success": False, "collided": True}, [cand(40, False, True, 2.5)] * 2)
    report("obstacle_avoidance_002", True, {"success": True}, [cand(70, True, short=1.3), cand(90, True, short=0.1)])
    report("turning_000", False, {"success": False}, [cand(60, False)])  # refused, ends outside
    assert stage1_table.main([f"val={run}"]) == 0
    lines = capsys.readouterr().out.strip().split("\n\n")[2].splitlines()
    rows = {line.split(" | ")[3]: line for line in lines[2:]}
    assert rows["obstacle_avoidance"].endswith("| 2 | 1 | 1 | 0 | 2 of 5 | 1.30 |")  # the largest on a true clip
    assert rows["turning"].endswith("| 1 | 0 | 0 | 1 | 0 of 1 | 0.00 |")
    assert rows["all"].endswith("| 3 | 1 | 1 | 1 | 2 of 6 | 1.30 |")
