"""The README's Stage I table from `action-agent experiment` runs: one row per run, world and judge named.

    .venv/bin/action-agent experiment --sim-suite g1 --split val --agentic-only --out outputs/s1_val
    .venv/bin/action-agent experiment --sim-suite g1 --split val --agentic-only --generator sim-oracle,egomotion \\
        --evaluator metric-oracle --out outputs/s1_val_oracle
    .venv/bin/python benchmarks/stage1_table.py val=outputs/s1_val val=outputs/s1_val_oracle

Each argument is SPLIT=DIR (the run's `--out`); the world (non-privileged, or the oracle generator it used)
and the judge (pixels only, or the oracle judge that reads a rehearsal's facts) are read from the run's own
results.json.
"""

from __future__ import annotations

import argparse
import json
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", metavar="SPLIT=DIR")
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
