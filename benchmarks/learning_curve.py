"""FlowDiT's learning curve: SR / DA / ATE against training samples, per task category, from lerobot-eval.

    python benchmarks/learning_curve.py --dataset data/g1_sim --out outputs/curve \
        --budgets 12000,48000,144000,480000 [--dataset data/g1_sim_1000 ...] [--baselines diffusion,multi_task_dit]

For every dataset and budget (in samples: steps x batch size) one FlowDiT run is trained with
lerobot-train, with its own full learning-rate schedule, so each point is what a user gets from training
for that many samples. Each checkpoint is evaluated with lerobot-eval on all G1 val and test tasks (expert
rehearsals as references), open and closed loop, in fp32. LeRobot's `diffusion` and `multi_task_dit`
are trained on the same data for the largest budget's samples and evaluated the same way. With
`--stage1-references`, Stage I (offline backends, honest mode: first frame and instruction only) imagines
a reference for every val and test task, and the largest budget's checkpoint is evaluated on those too.

Everything is resumable: a finished checkpoint or evaluation is never redone, an interrupted training
run resumes from its last saved step (`--save-every`, LeRobot's `--resume=true`), and `curve.json` /
`curve.png` / `curve.md` are rewritten after every evaluation; a later invocation with other datasets or
budgets adds its points to the same study. Run it in the background with an explicit thread count:

    OMP_NUM_THREADS=2 nohup python benchmarks/learning_curve.py ... > curve.log 2>&1 &
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from actionnav.envs.report import load_records
from lerobot_policy_flowdit.report import EvalRun, baseline_env, evaluate, train_baseline
from lerobot_policy_flowdit.subprocs import cores_each, entry_point, run_logged, say, thread_limit, train_resumable

SPLITS = ("val", "test")
MODES = ("open", "closed")
# issue targets drawn on the plot: {metric: {mode: value}}
TARGETS = {"SR": {"closed": 70.0, "open": 60.0}, "DA": {"closed": 80.0, "open": 80.0},
           "ATE_m": {"closed": 0.3, "open": 0.3}}
ALL_TASKS = 16  # tasks per category to evaluate: more than any G1 category has, i.e. all of them
FOLLOW_CLEARANCE_M = 0.3  # a reference route keeping this much room from obstacles leaves a policy room to track it


@dataclass(frozen=True)
class Study:
    out: Path
    batch_size: int
    save_every: int
    train_args: tuple[str, ...]
    device: str
    parallel: int = 2


def _train_args(dataset: Path, vision: str, text: str) -> list[str]:
    sidecar = json.loads((dataset / "meta" / "action_agent.json").read_text())
    return [f"--dataset.repo_id=local/{dataset.name}", f"--dataset.root={dataset}",
            f"--dataset.episodes={json.dumps(sidecar['splits']['train'])}",
            f"--policy.vision_backbone={vision}", f"--policy.text_encoder={text}"]


def train_to(study: Study, run: Path, steps: int, base_args: list[str], log: Path,
             start: tuple[str, ...] = ("--policy.type=flowdit",)) -> Path:
    """The final checkpoint of a FlowDiT run of `steps` in `run`: trained, or resumed after an interruption.

    `start` is where the policy comes from: a fresh FlowDiT, or `--policy.path=CKPT` to go on from one.
    """
    return train_resumable(run, steps, [*start, *base_args, *study.train_args, "--log_freq=100",
                                        f"--batch_size={study.batch_size}", "--policy.push_to_hub=false",
                                        "--wandb.enable=false", f"--policy.device={study.device}"],
                           log, study.save_every, f"{run.parent.name} / {run.name}")


def eval_checkpoint(study: Study, name: str, policy: Path, closed_options: tuple[str, ...],
                    env_args: dict[str, Any] | None = None, policy_args: dict[str, Any] | None = None,
                    references: dict[str, Path] | None = None,
                    splits: tuple[str, ...] | None = None) -> dict[str, Any]:
    """{split/mode: {suite: summary}} for each of `splits` (default: SPLITS) and every execution mode of one checkpoint.

    `references`: a goal-video dataset per split to use instead of the expert's rehearsals.

    Runs `study.parallel` lerobot-eval processes at a time, each with an equal share of the threads
    (an episode is mostly single-threaded stepping, so this is faster than one process with all of them).
    """
    runs = {f"{split}/{mode}": EvalRun(f"{name}_{split}_{mode}", policy, split=split, policy_args={
        "use_amp": False, **(policy_args or {}), **({"closed_loop": mode == "closed"} if mode in MODES else {})},
        env_args={**(env_args or {}), **({"reference_dataset": references[split]} if references else {})})
        for split in (splits or SPLITS) for mode in closed_options}
    with thread_limit(cores_each(study.parallel)), ThreadPoolExecutor(study.parallel) as pool:
        list(pool.map(lambda run: evaluate(run, study.out, ALL_TASKS, None, study.device), runs.values()))
    return {key: json.loads((study.out / "evals" / run.name / "actionnav_metrics.json").read_text())["per_suite"]
            for key, run in runs.items()}


def stage1_references(study: Study) -> tuple[dict[str, Path], dict[str, Any]]:
    """Stage I's goal-video dataset for every G1 task of each split, and how many of them Stage I passed.

    `action-agent suite` with its offline defaults, one process per split; it resumes a split it had begun.
    """
    from actionnav import schema

    def one(split: str) -> Path:
        out = study.out / "stage1" / split
        if not (out / "dataset" / schema.SIDECAR_FILE).exists():
            say(f"Stage I: every G1 {split} task -> {out}")
            run_logged([entry_point("action-agent"), "suite", "--sim-suite", "g1", "--split", split,
                        "--out", str(out), "--quiet"], study.out / "logs" / f"stage1_{split}.log")
        return out

    with thread_limit("1"), ThreadPoolExecutor(len(SPLITS)) as pool:
        outs = dict(zip(SPLITS, pool.map(one, SPLITS), strict=True))
    stats = {}
    for split, out in outs.items():
        reports = [json.loads(f.read_text()) for f in sorted((out / "tasks").glob("*/report.json"))]
        # read after the loop has finished: which references the simulator finds reach the goal
        reaching = sorted(r["task_id"] for r in reports if r.get("facts", {}).get("success"))
        # ... and how close each of those routes passes a solid obstacle (the rehearsal's body clearance)
        clearance = {r["task_id"]: round(float(r["facts"]["min_clearance"]), 3) for r in reports
                     if r["task_id"] in reaching and r["facts"].get("min_clearance") is not None}
        stats[split] = {"tasks": len(reports), "passed": sum(bool(r["passed"]) for r in reports),
                        "reach_goal_in_sim": len(reaching), "reaching": reaching, "clearance": clearance}
    return {split: out / "dataset" for split, out in outs.items()}, stats


def split_by_reference(study: Study, name: str, stats: dict[str, Any],
                       modes: tuple[str, ...] = MODES) -> dict[str, Any]:
    """{split/mode: [successes, episodes] where the Stage I reference reaches the goal, and where it does not}.

    Tells the policy's errors from the references' own: following a reference that misses the goal fails.
    Where the references record their clearance, the reaching ones are split again: `clear` keeps at least
    FOLLOW_CLEARANCE_M from every solid obstacle, `tight` passes closer (a route a policy must follow to
    within a few centimetres).
    """
    out = {}
    for split in SPLITS:
        reaching = set(stats[split]["reaching"])
        clearance = stats[split].get("clearance", {})
        for mode in modes:
            # each task's latest run only: an evaluation stopped and run again appends to the same file
            episodes = load_records(study.out / "evals" / f"{name}_{split}_{mode}")
            on = [e for e in episodes if e["task_id"] in reaching]
            groups = [("reaching", on), ("missing", [e for e in episodes if e["task_id"] not in reaching])]
            if clearance:
                groups += [("clear", [e for e in on if clearance.get(e["task_id"], 0.0) >= FOLLOW_CLEARANCE_M]),
                           ("tight", [e for e in on if clearance.get(e["task_id"], 0.0) < FOLLOW_CLEARANCE_M])]
            out[f"{split}/{mode}"] = {key: [sum(e["success"] > 0 for e in group), len(group)] for key, group in groups}
    return out


def _stage1_table(results: dict[str, Any]) -> str:
    lines = ["| dataset | samples | split | mode | Stage I passed | references reaching the goal (sim, after the loop) "
             "| SR (%) | successes where the reference reaches the goal | where it does not "
             f"| of the reaching: where it keeps {FOLLOW_CLEARANCE_M} m from obstacles | where it passes closer |",
             "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for point in (p for p in results["points"] if _refs(p) == "stage1"):
        for key, suites in point["eval"].items():
            split, mode = key.split("/")
            st, by = point["stage1"][split], point.get("by_reference", {}).get(key)  # absent until evaluated
            split_cells = " | ".join(f"{by[k][0]} / {by[k][1]}" if by and k in by else "-"
                                     for k in ("reaching", "missing", "clear", "tight"))
            lines.append(f"| {point['dataset']} | {point['samples']} | {split} | {mode} | {st['passed']} / {st['tasks']} | "
                         f"{st['reach_goal_in_sim']} / {st['tasks']} | {suites['g1/all']['SR']:.1f} | {split_cells} |")
    return "\n".join(lines) if len(lines) > 2 else ""


def _table(results: dict[str, Any]) -> str:
    lines = ["| dataset | policy | samples | references | split | mode | SR (%) | DA (%) | ATE (m) | collisions (%) "
             "| per category SR (%) |", "|---|---|---:|---|---|---|---:|---:|---:|---:|---|"]
    for point in results["points"]:
        for key, suites in point["eval"].items():
            split, mode = key.split("/")
            total = suites["g1/all"]
            cats = ", ".join(f"{k.split('/')[1]} {v['SR']:.0f}" for k, v in suites.items() if not k.endswith("/all"))
            lines.append(f"| {point['dataset']} | {point['policy']} | {point['samples']} | {_refs(point)} | {split} | {mode} | "
                         f"{total['SR']:.1f} | {total['DA']:.1f} | {total['ATE_m']:.3f} | "
                         f"{total['collision_rate']:.0f} | {cats} |")
    return "\n".join(lines)


def _refs(point: dict[str, Any]) -> str:
    return point.get("references", "expert")


def curve_series(results: dict[str, Any], split: str, metric: str) -> list[tuple[str, str, list[int], list[float]]]:
    """One (kind, label, samples, values) per line of a panel: FlowDiT per dataset and mode (its closed-loop
    SR also per category), Stage I references per dataset and mode, each baseline per dataset."""
    groups: dict[tuple[str, str], dict[int, float]] = {}

    def put(kind: str, label: str, point: dict[str, Any], summary: dict[str, float]) -> None:
        groups.setdefault((kind, label), {})[point["samples"]] = summary[metric]

    for p in results["points"]:
        run = p["eval"]
        if p["policy"] != "flowdit":
            if f"{split}/policy" in run:
                put("baseline", f"{p['policy']} ({p['dataset']})", p, run[f"{split}/policy"]["g1/all"])
            continue
        for mode in (m for m in MODES if f"{split}/{m}" in run):
            if _refs(p) == "stage1":
                put("stage1", f"{p['dataset']} {mode}, Stage I references", p, run[f"{split}/{mode}"]["g1/all"])
                continue
            put(mode, f"{p['dataset']} {mode} (all)", p, run[f"{split}/{mode}"]["g1/all"])
            if metric == "SR" and mode == "closed":
                for suite in (k for k in run[f"{split}/{mode}"] if not k.endswith("/all")):
                    put("suite", f"{p['dataset']} closed {suite.split('/')[1]}", p, run[f"{split}/{mode}"][suite])
    return [(kind, label, sorted(v), [v[x] for x in sorted(v)]) for (kind, label), v in groups.items()]


def plot_curve(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = (("SR", "SR (%)"), ("DA", "DA (%)"), ("ATE_m", "ATE (m)"))
    fig, axes = plt.subplots(len(SPLITS), len(metrics), figsize=(13, 8), squeeze=False)
    look = {"open": dict(ls="--", marker="o", lw=2), "closed": dict(ls="-", marker="o", lw=2),
            "suite": dict(ls=":", marker=".", lw=1, alpha=0.8), "stage1": dict(ls="none", marker="^", ms=8),
            "baseline": dict(ls="-.", marker="x", ms=8, lw=1)}
    names = list(dict.fromkeys(n for split in SPLITS for _, n, _, _ in curve_series(results, split, "SR")))
    colour = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(names)}  # one colour per line in every panel
    for r, split in enumerate(SPLITS):
        for c, (metric, label) in enumerate(metrics):
            ax = axes[r][c]
            for kind, name, xs, ys in curve_series(results, split, metric):
                ax.plot(xs, ys, label=name, color=colour[name], **look[kind])
            for mode, target in TARGETS[metric].items():
                ax.axhline(target, color="grey", ls=look[mode]["ls"], lw=0.8, alpha=0.6)
            ax.set_xscale("log")
            budgets = sorted({p["samples"] for p in results["points"]})
            ax.set_xticks(budgets, [f"{b / 1000:g}k" for b in budgets])  # the budgets, not log-axis minor ticks
            ax.minorticks_off()
            ax.set_xlabel("training samples")
            ax.set_title(f"G1 {split}: {label}")
            if metric != "ATE_m":
                ax.set_ylim(0, 100)
    legend = {n: h for ax in axes.flat for h, n in zip(*ax.get_legend_handles_labels(), strict=True)}
    fig.legend(list(legend.values()), list(legend), fontsize=7, loc="lower center", ncol=4, frameon=False)
    fig.suptitle("grey lines: targets (closed loop solid, open loop dashed)", fontsize=8)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _load(out: Path) -> dict[str, Any]:
    """The study so far: later invocations (other datasets, more budgets) add to it."""
    path = out / "curve.json"
    return json.loads(path.read_text()) if path.exists() else {"points": []}


def _add(results: dict[str, Any], point: dict[str, Any]) -> None:
    def key(p: dict[str, Any]) -> tuple:
        return p["dataset"], p["policy"], p["samples"], _refs(p)

    results["points"] = [p for p in results["points"] if key(p) != key(point)] + [point]
    results["points"].sort(key=key)


def _save(study: Study, results: dict[str, Any]) -> None:
    (study.out / "curve.json").write_text(json.dumps(results, indent=2))
    (study.out / "curve.md").write_text("\n\n".join(filter(None, (_table(results), _stage1_table(results)))) + "\n")
    plot_curve(results, study.out / "curve.png")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, action="append", required=True, help="a G1 sim dataset (repeatable)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--budgets", default="12000,48000,144000,480000", help="training samples, ascending")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--save-every", type=int, default=2000, help="steps between crash-recovery checkpoints")
    ap.add_argument("--baselines", default="diffusion,multi_task_dit", help="comma list; '' to skip")
    ap.add_argument("--backbones", type=Path, default=None,
                    help="folder with dinov2-tiny/ and clip-text-tiny/ (default: the demo's tiny random encoders under --out)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--stage1-references", action="store_true",
                    help="also evaluate the largest budget on references Stage I imagines for every val/test task")
    ap.add_argument("--parallel-evals", type=int, default=2, help="lerobot-eval processes at a time")
    ap.add_argument("train_args", nargs="*", help="extra lerobot-train flags after --, e.g. -- --policy.model_preset=small")
    a = ap.parse_args(argv)
    from lerobot_flowdit.tiny_backbones import save_tiny_backbones

    out = a.out.resolve()
    study = Study(out, a.batch_size, a.save_every, tuple(a.train_args), a.device, max(1, a.parallel_evals))
    vision, text = save_tiny_backbones(a.backbones or out / "backbones")
    budgets = sorted(int(b) for b in a.budgets.split(",") if b)
    results = _load(out)
    results.update({"batch_size": a.batch_size, "train_args": list(a.train_args), "references": "expert rehearsals (Stage I goal videos where a point says stage1)",
                    "eval_precision": "fp32"})
    for dataset in (d.resolve() for d in a.dataset):
        base = _train_args(dataset, str(vision), str(text))
        last = None
        for samples in budgets:
            steps = max(1, samples // a.batch_size)
            run = out / "runs" / dataset.name / f"{steps * a.batch_size}"
            last = train_to(study, run, steps, base, out / "logs" / f"train_{dataset.name}_{steps}.log")
            _add(results, {"dataset": dataset.name, "policy": "flowdit", "samples": steps * a.batch_size,
                           "checkpoint": str(last), "eval": eval_checkpoint(study, f"{dataset.name}_{steps}", last, MODES)})
            _save(study, results)
        if a.stage1_references and last is not None:
            refs, stats = stage1_references(study)
            name = f"{dataset.name}_{steps}_stage1"
            _add(results, {"dataset": dataset.name, "policy": "flowdit", "samples": steps * a.batch_size,
                           "references": "stage1", "stage1": stats, "checkpoint": str(last),
                           "eval": eval_checkpoint(study, name, last, MODES, references=refs),
                           "by_reference": split_by_reference(study, name, stats)})
            _save(study, results)
        for kind in (k for k in a.baselines.split(",") if k) if last is not None else ():
            ckpt = train_baseline(kind, last, out / dataset.name, a.device, a.save_every)
            _add(results, {"dataset": dataset.name, "policy": kind, "samples": steps * a.batch_size,
                           "checkpoint": str(ckpt),
                           "eval": eval_checkpoint(study, f"{dataset.name}_{kind}_{steps}", ckpt, ("policy",),
                                                   baseline_env(ckpt))})
            _save(study, results)
    print(_table(results))
    print(_stage1_table(results))
    print(f"\n{out / 'curve.json'}, {out / 'curve.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
