"""The Stage I table (docs/results.md) from `action-agent experiment` runs: one row per run, world and judge named.

    .venv/bin/action-agent experiment --sim-suite g1 --split val --agentic-only --out outputs/s1_val
    .venv/bin/action-agent experiment --sim-suite g1 --split val --agentic-only --generator sim-oracle,egomotion \\
        --evaluator metric-oracle --out outputs/s1_val_oracle
    .venv/bin/python benchmarks/stage1_table.py val=outputs/s1_val val=outputs/s1_val_oracle

Each argument is SPLIT=DIR (the run's `--out`); the world (non-privileged, or the oracle generator it used)
and the judge (pixels only, or the oracle judge that reads a rehearsal's facts) are read from the run's own
results.json. A second table splits each run's agentic condition by task category (from its task reports):
how many returned clips reach the goal in the simulator (sim truth, read after the loop), how many the
judge accepted and how many of those are true (precision), and the judge's precision, recall and
agreement with the truth over every candidate clip.
"""

from __future__ import annotations

import argparse
import json
from functools import cache
from pathlib import Path


def _agreement(c: dict[str, int]) -> str:
    n = sum(c.values())
    return f"{100.0 * (c['tp'] + c['tn']) / n:.0f}% (n={n})" if n else "n/a"


def row(split: str, run: Path) -> str:
    results = json.loads((run / "results.json").read_text())
    gens = results["config"]["generators"]
    oracle = [g for g in gens if "oracle" in g]
    world = f"**oracle** ({', '.join(oracle)})" if oracle else "I_0 only (`sim`)"
    evaluator = results["config"]["evaluator"]
    judge = f"**oracle** ({evaluator})" if "oracle" in evaluator else f"`{evaluator}`"
    single, agentic = results["rows"]["single-shot"]["all"], results["rows"]["agentic"]["all"]
    memory = results["rows"].get("agentic + memory", {}).get("all")
    truth = agentic["sim_pass"]
    cells = [split, world, judge, f"{results['tasks']}", f"{single['pass']:.0f}%", f"{agentic['pass']:.0f}%",
             f"{memory['pass']:.0f}%" if memory else "-", f"{agentic['iterations']:.2f}",
             "n/a" if truth != truth else f"{truth:.0f}%",  # NaN: no sim-rendered clip
             _agreement(results["judge_vs_sim_success_all_candidates"]),
             _agreement(results["video_only_judge_vs_sim_success_returned"])]
    return "| " + " | ".join(cells) + " |"


def _pct(num: int, den: int) -> str:
    return f"{100.0 * num / den:.0f}%" if den else "n/a"


KEYS = ("n", "true", "acc", "acc_true", "iters", "tp", "fp", "fn", "tn", "collides", "acc_out", "ref_out", "cand_coll")


@cache
def _counts(run: Path, tau: float, first: int | None) -> dict[str, dict[str, float]]:
    """Per-category counts (read once per run: both tables use them) of one run's agentic condition, from its task reports, plus "all"; with `first`, only
    each category's first tasks (the demo evaluates the first four of each)."""
    cats: dict[str, dict[str, float]] = {}
    for report in sorted((run / "agentic" / "tasks").glob("*/report.json")):
        r = json.loads(report.read_text())
        if first is not None and int(r["task_id"].rsplit("_", 1)[-1]) >= first:
            continue
        cat = str(r.get("category") or r["task_id"].split("_", 2)[-1].rsplit("_", 1)[0])
        c = cats.setdefault(cat, {**dict.fromkeys(KEYS, 0), "true_shortfall": 0.0})
        facts = r.get("facts", {})
        truth, accepted = bool(facts.get("success")), bool(r["passed"])
        c["n"] += 1
        c["true"] += truth
        c["acc"] += accepted
        c["acc_true"] += accepted and truth
        c["iters"] += int(r["iterations"])
        if not truth:  # the returned clip's miss: it collides, or it ends outside the goal, accepted or not
            c["collides" if facts.get("collided") else "acc_out" if accepted else "ref_out"] += 1
        for h in r.get("history", []):
            if "success" not in h.get("facts", {}):
                continue  # an exploring clip, or a clip with no rehearsal: no candidate to check
            j = h["mean"] is not None and h["mean"] >= tau and not h.get("critique", {}).get("blocking")
            t = bool(h["facts"]["success"])
            c["tp" if j and t else "fp" if j else "fn" if t else "tn"] += 1
            c["cand_coll"] += bool(h["facts"].get("collided"))
            short = h.get("critique", {}).get("measurements", {}).get("plan_shortfall_m")
            if t and short is not None:
                c["true_shortfall"] = max(c["true_shortfall"], float(short))
    if cats:
        cats["all"] = {**{k: sum(c[k] for c in cats.values()) for k in KEYS},
                       "true_shortfall": max(c["true_shortfall"] for c in cats.values())}
    return cats


def _run_labels(run: Path) -> tuple[float, str, str]:
    results = json.loads((run / "results.json").read_text())
    tau = float(results.get("config", {}).get("tau", 80.0))
    world = "oracle" if any("oracle" in g for g in results["config"]["generators"]) else "I_0 only"
    judge = "oracle" if "oracle" in results["config"]["evaluator"] else "pixels"
    return tau, world, judge


def category_rows(split: str, run: Path, first: int | None = None) -> list[str]:
    """Per-category lines of one run's agentic condition: returned clips true, accepted, precision, recall,
    agreement over every candidate."""
    tau, world, judge = _run_labels(run)
    lines = []
    for cat, c in _counts(run, tau, first).items():
        cand = c["tp"] + c["fp"] + c["fn"] + c["tn"]
        lines.append(f"| {split} | {world} | {judge} | {cat} | {c['n']} | {_pct(c['true'], c['n'])} | {_pct(c['acc'], c['n'])} | "
                     f"{_pct(c['acc_true'], c['acc'])} | {c['iters'] / c['n']:.2f} | {_pct(c['tp'], c['tp'] + c['fp'])} | "
                     f"{_pct(c['tp'], c['tp'] + c['fn'])} | {_pct(c['tp'] + c['tn'], cand)} (n={cand}) |")
    return lines


def failure_rows(split: str, run: Path, first: int | None = None) -> list[str]:
    """Per-category lines of how the returned clips miss (they collide, or end outside the goal accepted or
    refused), candidates that collide, and the largest shortfall of its own plan the judge read on a true one."""
    tau, world, judge = _run_labels(run)
    lines = []
    for cat, c in _counts(run, tau, first).items():
        cand = c["tp"] + c["fp"] + c["fn"] + c["tn"]
        lines.append(f"| {split} | {world} | {judge} | {cat} | {c['n'] - c['true']} | {c['collides']} | {c['acc_out']} | "
                     f"{c['ref_out']} | {c['cand_coll']} of {cand} | {c['true_shortfall']:.2f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", metavar="SPLIT=DIR")
    parser.add_argument("--first", type=int, help="category table over each category's first N tasks only")
    args = parser.parse_args(argv)
    print("| split | world | judge | tasks | single-shot pass | agentic pass | + memory pass | agentic iters | "
          "sim truth (agentic) | judge vs truth, every candidate | video-only judge vs truth, returned |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for item in args.runs:
        split, _, folder = item.partition("=")
        if not folder:
            parser.error(f"{item!r}: give SPLIT=DIR, e.g. val=outputs/s1_val")
        if not (Path(folder) / "results.json").is_file():
            parser.error(f"{folder} has no results.json: run `action-agent experiment --out {folder}` first")
        print(row(split, Path(folder)))
    tables = (
        ("tasks | returned clip true (sim) | judge accepted | accepted that are true | iters | judge precision, every "
         "candidate | recall | agreement", 8, category_rows),
        ("returned clips that miss | collide | accepted, end outside the goal | refused, end outside the goal | "
         "candidates that collide | largest plan shortfall read on a true candidate (m)", 6, failure_rows),
    )
    for columns, numeric, rows in tables:
        print(f"\n| split | world | judge | category | {columns} |")
        print("|---|---|---|---|" + "---:|" * numeric)
        for item in args.runs:
            split, _, folder = item.partition("=")
            print("\n".join(rows(split, Path(folder), args.first)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
