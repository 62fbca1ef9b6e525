"""`action-agent imagine | suite | merge | experiment` (wired into the console script by the caller)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from actionnav.envs.tasks import SUITES
from stage1_agent.config import Stage1Config, add_backend_args
from stage1_agent.records import EMBODIMENTS, InputError, Task

log = logging.getLogger("stage1_agent.cli")


def output_problem(out: Path) -> str | None:
    """Why `out` cannot take a command's outputs (a file, or under a folder this user cannot write), or None."""
    if out.exists() and not out.is_dir():
        return f"--out {out} is a file: give a folder (it is created if missing)"
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        return f"--out {out}: {probe} is a file, not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"--out {out}: no permission to write in {probe}; choose another folder"
    return None


def _suite_tasks(args: argparse.Namespace) -> list[Task]:
    from stage1_agent.tasks import load_task_file, sim_suite, sim_variants, unique_ids

    tasks: list[Task] = []
    if args.tasks:
        tasks += load_task_file(args.tasks)
    for emb in (args.sim_suite or "").split(","):
        if not emb.strip():
            continue
        if args.variants is not None:
            tasks += sim_variants(emb.strip(), args.split, args.variants, args.variant_start, with_image=args.with_images)
        else:
            tasks += sim_suite(emb.strip(), args.split, with_image=args.with_images)
    if not tasks:
        raise InputError("give --tasks FILE and/or --sim-suite g1,drone,wheeled")
    return unique_ids(tasks)


def cmd_imagine(args: argparse.Namespace) -> int:
    from stage1_agent.runner import loop_for, run_task, setup_logging
    from stage1_agent.tasks import task_from_flags

    cfg = Stage1Config.from_args(args)
    task = task_from_flags(task=args.task, instruction=args.instruction, image=args.image, embodiment=args.embodiment,
                           goal_image=args.goal_image, task_id=args.task_id)
    out: Path = args.out
    setup_logging(out)
    report = run_task(loop_for(cfg, out), task, out, cfg, resume=False)
    print(json.dumps({k: report[k] for k in ("task_id", "passed", "iterations", "scores", "generator", "stopped")}))
    return 0 if report["passed"] else 2


def cmd_suite(args: argparse.Namespace) -> int:
    from stage1_agent.dataset import build_goal_dataset
    from stage1_agent.runner import is_done, load_report, run_suite, setup_logging, task_dir
    from stage1_agent.tasks import parse_shard, shard

    cfg = Stage1Config.from_args(args)
    out: Path = args.out
    setup_logging(out)
    index, count = parse_shard(args.shard)
    every = _suite_tasks(args)
    tasks = shard(every, index, count)
    log.info("suite shard %d/%d: %d tasks", index, count, len(tasks))
    outcome = run_suite(cfg, tasks, out, resume=not args.no_resume, progress=not args.quiet)
    if not args.no_dataset:
        # Every finished task of the suite in this folder, in suite order: shards that share the folder then
        # leave one dataset with all of them, not each its own share; shards in their own folders are merged.
        mine = {t.task_id: r for t, r in zip(tasks, outcome.reports, strict=True)}
        rows = [(task_dir(out, t), mine[t.task_id] if t.task_id in mine else load_report(out, t))
                for t in every if t.task_id in mine or is_done(out, t)]
        n = build_goal_dataset(rows, out / "dataset", repo_id=args.repo_id)
        log.info("wrote %d episodes to %s", n, out / "dataset")
        if args.push_to_hub:
            from stage1_agent.dataset import push_goal_dataset

            push_goal_dataset(out / "dataset", args.repo_id, private=args.private)
    passed = sum(r["passed"] for r in outcome.reports)
    failed = [r["task_id"] for r in outcome.reports if r.get("error")]
    print(json.dumps({"tasks": len(outcome.reports), "passed": passed, "skipped_finished": outcome.skipped,
                      "backend_failed": failed, "dataset": None if args.no_dataset else str(out / "dataset")}))
    return 1 if failed else 0  # rerun the same command to retry the failed tasks


def cmd_merge(args: argparse.Namespace) -> int:
    from stage1_agent.dataset import merge_goal_datasets
    from stage1_agent.memory import LongTermMemory
    from stage1_agent.runner import MEMORY

    roots = [(p / "dataset") if (p / "dataset" / "meta").exists() else p for p in args.inputs]
    n = merge_goal_datasets(roots, args.out, repo_id=args.repo_id)
    if args.push_to_hub:
        from stage1_agent.dataset import push_goal_dataset

        push_goal_dataset(args.out, args.repo_id, private=args.private)
    memories = [p / MEMORY for p in args.inputs if (p / MEMORY).exists()]
    if memories:
        LongTermMemory.merge_files(memories, args.out.parent / f"{args.out.name}_long_term_memory.json")
    print(json.dumps({"episodes": n, "dataset": str(args.out), "memories_merged": len(memories)}))
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    from stage1_agent.experiment import run_experiment
    from stage1_agent.runner import setup_logging

    cfg = Stage1Config.from_args(args)
    setup_logging(args.out, "experiment.log")
    warmup: list[Task] = []
    if args.warmup_tasks:
        from stage1_agent.tasks import load_task_file

        warmup += load_task_file(args.warmup_tasks)
    embodiments = [e.strip() for e in (args.sim_suite or "").split(",") if e.strip()]
    if args.warmup and embodiments and not args.agentic_only:
        from stage1_agent.experiment import warmup_tasks

        for emb in embodiments:  # default: twice as many as the suite has of that embodiment
            warmup += warmup_tasks([emb], args.warmup if args.warmup > 0 else 2 * sum(SUITES[emb].values()))
    summary = run_experiment(cfg, _suite_tasks(args), args.out, resume=not args.no_resume, progress=not args.quiet,
                             warmup=warmup, memory=not args.agentic_only)
    print(summary["markdown"])
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="action-agent", description="Action Agent Stage I: agentic video imagination")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("imagine", help="run the loop on one task")
    p.add_argument("--instruction")
    p.add_argument("--image", type=Path)
    p.add_argument("--goal-image", type=Path)
    p.add_argument("--embodiment", choices=EMBODIMENTS)
    p.add_argument("--task", help="sim task id instead of a photo")
    p.add_argument("--task-id")
    p.add_argument("--out", type=Path, required=True)
    add_backend_args(p)
    p.set_defaults(func=cmd_imagine)
    for name, func, helptext in (("suite", cmd_suite, "run a task suite, write a goal-video dataset"),
                                 ("experiment", cmd_experiment, "single-shot vs agentic vs agentic + memory")):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--tasks", type=Path, help="JSONL/YAML task file")
        p.add_argument("--sim-suite", help="comma-separated embodiments of the sim task suite")
        p.add_argument("--with-images", action="store_true", help="render each sim task's first frame (for photo generators)")
        p.add_argument("--split", default="train")
        p.add_argument("--variants", type=int, metavar="N",
                       help="in place of each --sim-suite suite, N tasks on fresh scene seeds of --split in the suite's "
                            "category mix (more cases of a failure class; keep to train for tuning)")
        p.add_argument("--variant-start", type=int, metavar="K",
                       help="offset of --variants into the split's seed stream (default: the memory warm-up's, "
                            "`tasks.VARIANT_START`)")
        p.add_argument("--out", type=Path, required=True)
        p.add_argument("--no-resume", action="store_true")
        p.add_argument("--quiet", action="store_true")
        add_backend_args(p)
        if name == "experiment":
            p.add_argument("--warmup", type=int, default=-1, metavar="N",
                           help="memory condition: first learn on N sim tasks per --sim-suite embodiment from fresh "
                                "train-range scene seeds, none in any suite (default: twice the suite's size; 0: none)")
            p.add_argument("--warmup-tasks", type=Path, help="JSONL/YAML tasks the memory condition learns on first")
            p.add_argument("--agentic-only", action="store_true",
                           help="single-shot and agentic rows only (no memory conditions): a quarter of the time")
        if name == "suite":
            p.add_argument("--shard", help="I/N: run every N-th task starting at I")
            p.add_argument("--no-dataset", action="store_true")
            p.add_argument("--repo-id", default="local/stage1_goal_videos")
            _hub_args(p)
        p.set_defaults(func=func)
    p = sub.add_parser("merge", help="merge shard outputs into one dataset (LeRobot aggregate)")
    p.add_argument("inputs", nargs="+", type=Path, help="shard output folders or datasets")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--repo-id", default="local/stage1_goal_videos")
    _hub_args(p)
    p.set_defaults(func=cmd_merge)
    return parser


def _hub_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--push-to-hub", action="store_true", help="publish the dataset as --repo-id (token: HF_TOKEN)")
    p.add_argument("--private", action="store_true")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        problem = output_problem(args.out) if getattr(args, "out", None) is not None else None
        if problem:
            raise InputError(problem)
        return int(args.func(args))
    except InputError as err:  # one line and exit 2, like argparse's own errors
        parser.error(str(err))


if __name__ == "__main__":
    sys.exit(main())
