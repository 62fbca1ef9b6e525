"""benchmarks/gap_study.py: which checkpoints it trains or reuses, what it evaluates, the tables it writes."""

from __future__ import annotations

import json

import pytest

from benchmarks import gap_study


def test_gap_study_reuses_the_recipe_scratch_model_and_trains_the_gapped_one(tmp_path, monkeypatch, capsys):
    import lerobot_flowdit.tiny_backbones as tiny

    monkeypatch.setattr(tiny, "save_tiny_backbones", lambda root: (str(root / "v"), str(root / "t")))
    built, trained, reported = [], [], []
    def g1(out, workers, fraction=0.0):
        if fraction:
            built.append(fraction)
        return out / ("g1_sim_gap" if fraction else "g1_sim"), list(range(203))

    def train(study, run, data, episodes, flags, steps):
        trained.append((run, data, gap_study.g1_repo_id(data), steps))
        assert len(episodes) == 203  # the build's training episodes; train_policy takes the first 162
        return run / "checkpoints" / f"{steps:06d}" / "pretrained_model"

    def report(ckpt, out, **kw):
        reported.append((ckpt, out, kw))
        sr = 60.0 if "scratch" in str(ckpt) else 70.0
        return {"results": {"gaps": {f"{s}/{g}/{m}": {"SR": sr - 10 * (g != "none")} for s in kw["gap_splits"]
                                     for g in kw["gaps"] for m in kw["gap_modes"]}}}

    monkeypatch.setattr(gap_study, "make_g1", g1)
    monkeypatch.setattr(gap_study, "train_policy", train)
    monkeypatch.setattr(gap_study, "run_report", report)
    recipe, out = tmp_path / "recipe", tmp_path / "study"
    assert gap_study.main(["--out", str(out), "--recipe-out", str(recipe), "--gaps", "none,all", "--splits", "val",
                           "--modes", "closed,replay", "--gap-fraction", "0.4"]) == 0
    assert built == [0.4]
    assert [(r.name, d.name, repo, n) for r, d, repo, n in trained] == [
        ("scratch_162", "g1_sim", "local/recipe_g1_sim", 1600), ("gapped_162", "g1_sim_gap", "local/recipe_g1_sim_gap", 1600)]
    assert trained[0][0].parent == recipe / "runs" and trained[1][0].parent == out / "runs"
    assert [o.name for _, o, _ in reported] == ["gaps_identical", "gaps_gapped"]
    kw = reported[0][2]
    assert kw["tables"] == ("gaps",) and kw["gaps"] == ("none", "all") and kw["gap_modes"] == ("closed", "replay")
    assert kw["tasks_per_category"] >= 16 and kw["baselines"] == ()  # every task of every category, FlowDiT only
    md = (out / "gap_study.md").read_text()
    assert "trained on identical references" in md and "--gap-fraction 0.4" in md
    assert "| val | FlowDiT closed loop | 60.0 | 50.0 |" in md and "| val | FlowDiT closed loop | 70.0 | 60.0 |" in md
    assert set(json.loads((out / "gap_study.json").read_text())["policies"]) == {"identical", "gapped"}
    assert "blind replay" in capsys.readouterr().out
    # a later run of one policy (other modes) replaces that policy's rows and keeps the other's
    assert gap_study.main(["--out", str(out), "--recipe-out", str(recipe), "--gaps", "none", "--splits", "val",
                           "--modes", "open", "--policies", "identical"]) == 0
    rows = json.loads((out / "gap_study.json").read_text())["policies"]
    assert set(rows) == {"identical", "gapped"} and set(rows["identical"]) == {"val/none/open"}
    assert "val/all/replay" in rows["gapped"]


@pytest.mark.parametrize("flags, message", [(["--policies", "both"], "choose from"),
                                            (["--modes", "blind"], "choose from"),
                                            (["--gap-fraction", "0"], "share in (0, 1]")])
def test_gap_study_refuses_bad_flags_before_building_anything(flags, message, tmp_path, capsys):
    with pytest.raises(SystemExit):
        gap_study.main(["--out", str(tmp_path / "study"), *flags])
    assert message in capsys.readouterr().err and not (tmp_path / "study").exists()
