"""Paper Stage I study on our suite: single-shot vs agentic vs agentic with long-term memory.

Single-shot is iteration 1 of the agentic run without memory: the same deterministic first attempt
(same prompt, seed and generator), so it is exactly "the best first attempt the system can make".
Long-term memory persists across tasks and runs, so the memory condition first learns on warm-up tasks
that are not in the suite (fresh scene seeds of the train range), then goes on learning online through
the suite in task order. The cold-start condition runs the suite from an empty memory (online only).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from stage1_agent.config import Stage1Config
from stage1_agent.explore import EXPLORE
from stage1_agent.records import Task
from stage1_agent.runner import MEMORY, run_suite, task_dir
from stage1_agent.tasks import sim_variants

EMB_NAMES = {"g1": "Unitree G1 (humanoid)", "drone": "Drone", "wheeled": "Mobile robot (wheeled)"}


def _single_shot(report: dict[str, Any], tau: float) -> dict[str, Any]:
    if not report["history"]:  # nothing was imagined (instruction not understood, backend failed)
        return report
    first = next((h for h in report["history"] if h.get("refinement") != EXPLORE), None)
    if first is None:  # the loop only explored
        return report | {"passed": False, "scores": None, "iterations": len(report["history"]), "facts": {}}
    scores = first["scores"]
    return report | {"passed": _judge_pass(first, tau), "scores": scores, "iterations": 1, "facts": first.get("facts", {})}


def _judge_pass(h: dict[str, Any], tau: float) -> bool:
    """The loop's own acceptance of one candidate: the tau rule, unless the safety veto blocks it."""
    return h["mean"] is not None and h["mean"] >= tau and not h.get("critique", {}).get("blocking")


def _rows(reports: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in reports:
        groups.setdefault(r["embodiment"], []).append(r)
    groups["all"] = list(reports)
    for emb, rs in groups.items():
        scored = [r["scores"] for r in rs if r["scores"]]
        truth = [bool(r["facts"]["success"]) for r in rs if "success" in r.get("facts", {})]
        out[emb] = {
            "n": len(rs),
            "pass": 100.0 * float(np.mean([r["passed"] for r in rs])) if rs else 0.0,
            # Sim ground truth of the returned (accepted or best) clip: true goal region, stopped, no collision.
            "sim_pass": 100.0 * float(np.mean(truth)) if truth else float("nan"),
            **{k: float(np.mean([s[k] for s in scored])) if scored else 0.0 for k in ("PA", "PP", "VQ")},
            "iterations": float(np.mean([r["iterations"] for r in rs])) if rs else 0.0,
        }
    return out


def best_so_far_curve(reports: list[dict[str, Any]], k_max: int) -> list[float]:
    """Mean over tasks of the best mean(PA, PP, VQ) found by iteration k (accepted tasks carry forward)."""
    curve = []
    for k in range(1, k_max + 1):
        vals = []
        for r in reports:
            means = [h["mean"] for h in r["history"][:k] if h["mean"] is not None]
            vals.append(max(means) if means else 0.0)
        curve.append(float(np.mean(vals)) if vals else 0.0)
    return curve


def confusion(pairs: list[tuple[bool, bool]]) -> dict[str, int]:
    """(judge pass, sim success) pairs -> counts."""
    c = {"tp": 0, "fp": 0, "fn": 0, "tn": 0}
    for judge, truth in pairs:
        c["tp" if judge and truth else "fp" if judge else "fn" if truth else "tn"] += 1
    return c


def _video_only_verdicts(reports: list[dict[str, Any]], tasks: list[Task], out: Path, cfg: Stage1Config) -> list[tuple[bool, bool]]:
    """Re-judge each returned sim video from its mp4 alone (no facts, no prompt) vs. the sim's success."""
    from stage1_agent.evaluators.metric import MetricEvaluator
    from stage1_agent.records import Prompt, Video
    from stage1_agent.video_io import read_mp4

    judge = MetricEvaluator()
    pairs = []
    for task, r in zip(tasks, reports, strict=True):
        if "success" not in r.get("facts", {}) or not r.get("video"):
            continue
        frames, fps = read_mp4(task_dir(out, task) / r["video"])
        ev = judge.evaluate(task, Video(frames, fps, r["generator"]), Prompt(""))
        pairs.append((bool(ev.scores is not None and ev.scores.mean >= cfg.tau), bool(r["facts"]["success"])))
    return pairs


def _fmt_table(rows: dict[str, dict[str, dict[str, float]]], order: list[str]) -> str:
    lines = ["| Embodiment | Condition | n | Pass (judge) | PA | PP | VQ | Mean iters | Pass (sim truth) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for emb in order:
        for cond, table in rows.items():
            if emb not in table:
                continue
            r = table[emb]
            lines.append(f"| {EMB_NAMES.get(emb, 'All')} | {cond} | {r['n']:.0f} | {r['pass']:.0f}% | {r['PA']:.1f} | "
                         f"{r['PP']:.1f} | {r['VQ']:.1f} | {r['iterations']:.2f} | "
                         + ("n/a |" if np.isnan(r["sim_pass"]) else f"{r['sim_pass']:.0f}% |"))
    return "\n".join(lines)


def _plot(curves: dict[str, list[float]], rows: dict[str, dict[str, dict[str, float]]], tau: float, path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, curve in curves.items():
        a.plot(range(1, len(curve) + 1), curve, marker="o", label=name)
    a.axhline(tau, ls="--", c="grey", lw=1, label=f"tau = {tau:.0f}")
    a.set(xlabel="iteration", ylabel="mean(PA, PP, VQ), best so far", title="Convergence")
    a.legend()
    embs = [e for e in ("g1", "drone", "wheeled", "all") if e in next(iter(rows.values()))]
    width = 0.8 / len(rows)
    for i, (cond, table) in enumerate(rows.items()):
        b.bar(np.arange(len(embs)) + i * width, [table[e]["pass"] for e in embs], width, label=cond)
    b.set_xticks(np.arange(len(embs)) + width * (len(rows) - 1) / 2, embs)
    b.set(ylabel="pass rate (%)", title="Pass rate by embodiment", ylim=(0, 100))
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def warmup_tasks(embodiments: list[str], count: int) -> list[Task]:
    """`count` sim tasks per embodiment on fresh train-range scene seeds, none of them in any split's suite."""
    return [t for emb in embodiments for t in sim_variants(emb, "train", count)]


def _memory_run(cfg: Stage1Config, tasks: list[Task], warmup: list[Task], out: Path, resume: bool,
                progress: bool) -> list[dict[str, Any]]:
    """Warm-up tasks, then the suite, with one long-term memory file (in `out`); the suite's reports."""
    mem_cfg = replace(cfg, use_long_term_memory=True, long_term_memory=str(out / MEMORY))
    if warmup:
        run_suite(mem_cfg, warmup, out / "warmup", resume=resume, progress=progress)
    return run_suite(mem_cfg, tasks, out, resume=resume, progress=progress).reports


def run_experiment(cfg: Stage1Config, tasks: list[Task], out: Path, *, resume: bool = True, progress: bool = True,
                   warmup: list[Task] | None = None, memory: bool = True) -> dict[str, Any]:
    """The study; `memory=False` runs the single-shot and agentic conditions only."""
    out.mkdir(parents=True, exist_ok=True)
    warmup = list(warmup or []) if memory else []
    no_mem = replace(cfg, use_long_term_memory=False)
    agentic = run_suite(no_mem, tasks, out / "agentic", resume=resume, progress=progress).reports
    single = [_single_shot(r, cfg.tau) for r in agentic]
    rows = {"single-shot": _rows(single), "agentic": _rows(agentic)}
    curves = {"agentic": best_so_far_curve(agentic, cfg.k_max)}
    runs = [agentic]
    with_memory: list[dict[str, Any]] = []
    if memory:
        with_memory = _memory_run(cfg, tasks, warmup, out / "agentic_memory", resume, progress)
        rows["agentic + memory"] = _rows(with_memory)
        curves["agentic + memory"] = best_so_far_curve(with_memory, cfg.k_max)
        runs.append(with_memory)
    if warmup:  # the same memory without the warm-up: what online learning within the suite alone gives
        cold = _memory_run(cfg, tasks, [], out / "agentic_memory_cold", resume, progress)
        rows["agentic + memory, cold start"] = _rows(cold)
        curves["agentic + memory, cold start"] = best_so_far_curve(cold, cfg.k_max)
        runs.append(cold)
    order = [e for e in ("g1", "drone", "wheeled") if any(t.embodiment == e for t in tasks)] + ["all"]

    # Judge vs. simulator ground truth, for every sim-rendered candidate the judge saw.
    iter_pairs = [(_judge_pass(h, cfg.tau), bool(h["facts"]["success"]))
                  for rs in runs for r in rs for h in r["history"] if "success" in h.get("facts", {})]
    collision_pairs = [(_judge_pass(h, cfg.tau), not h["facts"]["collided"])
                       for rs in runs for r in rs for h in r["history"] if "collided" in h.get("facts", {})]
    video_only = _video_only_verdicts(agentic, tasks, out / "agentic", cfg)
    oracle = [g for g in cfg.generators if "oracle" in g]
    summary: dict[str, Any] = {
        "rows": rows, "curves": curves,
        "mean_iterations": {name: table["all"]["iterations"] for name, table in rows.items() if name != "single-shot"},
        "memory_warmup_tasks": len(warmup),
        "stopped_by_memory": sum(str(r.get("stopped", "")).startswith("memory") for r in with_memory),
        "judge_vs_sim_success_all_candidates": confusion(iter_pairs),
        "judge_vs_sim_no_collision_all_candidates": confusion(collision_pairs),
        "video_only_judge_vs_sim_success_returned": confusion(video_only),
        "tasks": len(tasks), "tau": cfg.tau, "k_max": cfg.k_max, "config": cfg.to_dict(), "oracle": bool(oracle),
    }
    world = (f"PRIVILEGED (oracle) generators {oracle}: not what a real system can do" if oracle
             else "non-privileged world (generators see I_0 and the prompt only)")
    mem_note = ("no memory conditions (--agentic-only)" if not memory else
                f"learned on {len(warmup)} warm-up tasks outside the suite, then online through it" if warmup
                else "from empty, learned online through the suite")
    md = ["# Stage I: single-shot vs agentic" + (" vs agentic + long-term memory" if memory else ""), "",
          f"{len(tasks)} tasks, tau = {cfg.tau:.0f}, K_max = {cfg.k_max}; generators {cfg.generators}, VLM {cfg.vlm}, "
          f"judge {cfg.evaluator}, orchestrator {cfg.orchestrator}; {world}. Long-term memory: {mem_note}.", "",
          _fmt_table(rows, order), "",
          "Mean score (best so far) per iteration: " + ", ".join(
              f"{name}: " + " -> ".join(f"{v:.1f}" for v in c) for name, c in curves.items()), "",
          "Mean iterations: " + ", ".join(f"{name} {v:.2f}" for name, v in summary["mean_iterations"].items())
          + f"; tasks memory stopped early as a known dead end: {summary['stopped_by_memory']}.", ""]
    for key, title, truth in (("judge_vs_sim_success_all_candidates", "Judge pass vs sim success (every candidate)", "sim success"),
                              ("judge_vs_sim_no_collision_all_candidates", "Judge pass vs sim no-collision (every candidate)", "no collision"),
                              ("video_only_judge_vs_sim_success_returned", "Video-only judge (the mp4 alone, no prompt) pass vs sim success (returned videos)", "sim success")):
        c = summary[key]
        if sum(c.values()):
            n = sum(c.values())
            md += [f"**{title}** (n = {n}, agreement {100.0 * (c['tp'] + c['tn']) / n:.0f}%)", "",
                   f"| | {truth} | not {truth} |", "|---|---:|---:|",
                   f"| judge pass | {c['tp']} | {c['fp']} |", f"| judge fail | {c['fn']} | {c['tn']} |", ""]
    summary["markdown"] = "\n".join(md)
    (out / "results.md").write_text(summary["markdown"], encoding="utf-8")
    summary["plot"] = str(out / "results.png") if _plot(curves, rows, cfg.tau, out / "results.png") else None
    (out / "results.json").write_text(json.dumps({k: v for k, v in summary.items() if k != "markdown"}, indent=1))
    return summary
