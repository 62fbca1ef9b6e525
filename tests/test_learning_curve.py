"""The learning-curve study's bookkeeping: points replace their own key, the table and the plot read them."""

from benchmarks.learning_curve import _add, _table, plot_curve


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
    table = _table(results).splitlines()
    assert len(table) == 2 + 2 * 4 + 2  # header, 2 FlowDiT points x 4 runs, the baseline's 2 splits
    assert "| g1_450 | flowdit | 12000 | test | closed | 40.0 | 70.0 | 0.600 | 60 | turning 50 |" in table
    plot_curve(results, tmp_path / "curve.png")
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"
