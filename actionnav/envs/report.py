"""Aggregate per-episode nav metrics (JSON lines written by the envs) into SR / ATE / DA per suite.

    lerobot-eval --policy.path=CKPT --env.type=actionnav --env.metrics_dir=outputs/eval/g1 \
        --output_dir=outputs/eval/g1 ...
    python -m actionnav.envs.report --eval-dir outputs/eval/g1

Writes `<eval-dir>/actionnav_metrics.json` and prints a table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from actionnav.envs.gym_env import METRICS_FILE
from actionnav.envs.metrics import aggregate

REPORT_FILE = "actionnav_metrics.json"


def load_records(eval_dir: str | Path) -> list[dict[str, Any]]:
    """The episode records under `eval_dir` (recursively), in file order: for each task, its latest run's.

    A rerun into the same folder appends a new run's records; the earlier runs of those tasks are dropped.
    """
    records: list[dict[str, Any]] = []
    for path in sorted(Path(eval_dir).rglob(METRICS_FILE)):
        records += [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    latest: dict[tuple[str, str], str] = {}
    for r in records:
        key = (r.get("suite", ""), r.get("task_id", ""))
        latest[key] = max(latest.get(key, ""), r.get("run_id", ""))
    return [r for r in records if r.get("run_id", "") == latest[(r.get("suite", ""), r.get("task_id", ""))]]


def write_report(eval_dir: str | Path, records: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    records = load_records(eval_dir) if records is None else records
    if not records:
        raise SystemExit(f"no {METRICS_FILE} under {eval_dir}: pass --env.metrics_dir to lerobot-eval")
    report = {"per_suite": aggregate(records), "n_records": len(records)}
    Path(eval_dir).mkdir(parents=True, exist_ok=True)
    (Path(eval_dir) / REPORT_FILE).write_text(json.dumps(report, indent=2))
    return report


def format_table(report: dict[str, Any]) -> str:
    lines = [f"{'suite':32s} {'n':>4s} {'SR%':>6s} {'ATE m':>7s} {'DA%':>6s} {'SPL':>5s} {'nDTW':>5s}"]
    for k, v in report["per_suite"].items():
        lines.append(f"{k:32s} {v['n_episodes']:4d} {v['SR']:6.1f} {v['ATE_m']:7.3f} {v['DA']:6.1f} {v['SPL']:5.2f} {v['nDTW']:5.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="SR / ATE / DA per suite from actionnav episode metrics")
    ap.add_argument("--eval-dir", required=True, type=Path)
    a = ap.parse_args(argv)
    print(format_table(write_report(a.eval_dir)))


if __name__ == "__main__":
    main()
