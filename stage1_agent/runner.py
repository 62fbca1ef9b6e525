"""Running the loop on tasks and writing its outputs: one folder per task (video + report), resumable."""

from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from actionnav.files import atomic_write_json
from stage1_agent import registry
from stage1_agent.config import Stage1Config
from stage1_agent.loop import ImaginationLoop
from stage1_agent.memory import LongTermMemory, load_rules
from stage1_agent.records import InputError, LoopResult, Task
from stage1_agent.residency import memory_plan
from stage1_agent.video_io import write_mp4

log = logging.getLogger(__name__)
REPORT = "report.json"
ERROR = "error.json"  # a task whose backend failed: why, until a resumed run finishes it
VIDEO = "video.mp4"
COMMANDS = "commands.npy"
MEMORY = "long_term_memory.json"  # a run's long-term memory file, unless the config names one


def build_loop(cfg: Stage1Config, long_term: LongTermMemory) -> ImaginationLoop:
    generators = {name: registry.build("generator", name, cfg.options_for(name, "generator"))
                  for name in cfg.generators}
    loop = ImaginationLoop(
        generators=generators,
        vlm=registry.build("vlm", cfg.vlm, cfg.options_for(cfg.vlm, "vlm")),
        evaluator=registry.build("evaluator", cfg.evaluator, cfg.options_for(cfg.evaluator, "evaluator")),
        orchestrator=registry.build("orchestrator", cfg.orchestrator,
                                    cfg.options_for(cfg.orchestrator, "orchestrator")),
        long_term=long_term,
        rules=load_rules(cfg.rules),
        config=cfg.loop_config(),
    )
    if any(hasattr(c, "to_host") for c in loop.components):
        log.info("%s", memory_plan(loop.components))
    return loop


def memory_file(cfg: Stage1Config, out: Path) -> Path | None:
    """The long-term memory file a run writing into `out` learns into; None for the no-memory ablation."""
    if not cfg.use_long_term_memory:
        return None
    return Path(cfg.long_term_memory) if cfg.long_term_memory else out / MEMORY


def loop_for(cfg: Stage1Config, out: Path) -> ImaginationLoop:
    """The loop every command runs (imagine, suite, experiment, `action-agent run`): the configured
    backends, learning into the memory file of a run whose outputs go to `out`."""
    return build_loop(cfg, LongTermMemory(memory_file(cfg, out)))


def safe_name(task_id: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in task_id)


def task_dir(out: Path, task: Task) -> Path:
    return out / "tasks" / safe_name(task.task_id)


def is_done(out: Path, task: Task) -> bool:
    """A task is finished once its report exists (written last, atomically)."""
    return (task_dir(out, task) / REPORT).exists()


def load_report(out: Path, task: Task) -> dict[str, Any]:
    """A finished task's report."""
    return json.loads((task_dir(out, task) / REPORT).read_text())


def write_result(out: Path, task: Task, result: LoopResult, cfg: Stage1Config,
                 seconds: float) -> dict[str, Any]:
    folder = task_dir(out, task)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / ERROR).unlink(missing_ok=True)  # an earlier failure of this task is over
    video = result.best_video
    if video is not None:
        write_mp4(folder / VIDEO, video.frames, video.fps)
        if video.commands is not None:
            np.save(folder / COMMANDS, np.asarray(video.commands, dtype=np.float32))
    best = result.iterations[result.best_iteration - 1] if result.best_iteration else None
    report = {
        "task_id": task.task_id,
        "instruction": task.instruction,
        "embodiment": task.embodiment,
        "category": task.category,
        "passed": result.passed,
        "iterations": result.num_iterations,
        "best_iteration": result.best_iteration,
        "stopped": result.stopped,
        "scores": None if result.best_scores is None else result.best_scores.as_dict(),
        "mean": None if result.best_scores is None else round(result.best_scores.mean, 3),
        "generator": None if video is None else video.generator,
        "video": VIDEO if video is not None else None,
        "fps": None if video is None else video.fps,
        "facts": {} if best is None else best.facts,
        "backends": {"generators": cfg.generators, "vlm": cfg.vlm, "evaluator": cfg.evaluator,
                     "orchestrator": cfg.orchestrator},
        "tau": cfg.tau,
        "k_max": cfg.k_max,
        "seconds": round(seconds, 3),
        **_accelerator_peak(),
        "history": [r.to_dict() for r in result.iterations],
    }
    atomic_write_json(folder / REPORT, report)
    return report


def _accelerator_peak() -> dict[str, float]:
    """Peak CUDA memory so far (GB) when a model-backed backend put torch on a GPU; nothing otherwise."""
    torch = sys.modules.get("torch")
    if torch is None or not torch.cuda.is_available():
        return {}
    return {"cuda_peak_gb": round(torch.cuda.max_memory_allocated() / 2**30, 2)}


def imagine_task(loop: ImaginationLoop, task: Task, out: Path,
                 cfg: Stage1Config) -> tuple[LoopResult, dict[str, Any]]:
    """Run the loop on `task` and write its folder under `out`, then the memory: a memory file that cannot
    be written loses no finished task. The result (frames in memory) and the report."""
    start = time.perf_counter()
    result = loop.run(task, flush=False)
    report = write_result(out, task, result, cfg, time.perf_counter() - start)
    loop.flush()
    return result, report


def run_task(loop: ImaginationLoop, task: Task, out: Path, cfg: Stage1Config, *,
             resume: bool = True) -> dict[str, Any]:
    if resume and is_done(out, task):
        return load_report(out, task)
    result, report = imagine_task(loop, task, out, cfg)
    log.info("%s: %s after %d iteration(s), scores %s", task.task_id, "PASS" if result.passed else "FAIL",
             result.num_iterations, report["scores"])
    return report


def setup_logging(out: Path, name: str = "stage1.log") -> logging.Handler:
    out.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(out / name)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger("stage1_agent")
    root.setLevel(logging.INFO)
    root.addHandler(handler)
    return handler


@dataclass
class SuiteOutcome:
    reports: list[dict[str, Any]]
    skipped: int


def run_suite(cfg: Stage1Config, tasks: list[Task], out: Path, *, resume: bool = True,
              progress: bool = True) -> SuiteOutcome:
    """Run every task (skipping finished ones when resuming) with one shared long-term memory."""
    from tqdm import tqdm

    loop = loop_for(cfg, out)
    reports, skipped = [], 0
    bar = tqdm(tasks, desc="stage1", unit="task", disable=not progress)
    failed = 0
    for task in bar:
        if resume and is_done(out, task):
            skipped += 1
            reports.append(load_report(out, task))
            continue
        try:
            reports.append(run_task(loop, task, out, cfg, resume=resume))
        except (InputError, KeyboardInterrupt):
            raise
        except Exception as err:  # noqa: BLE001 - one task's backend failing must not end the suite
            failed += 1
            log.exception("%s: the backend failed; recorded as failed, a resumed run retries it",
                          task.task_id)
            reports.append(record_failure(out, task, err))
        passed = sum(r["passed"] for r in reports)
        bar.set_postfix(passed=f"{passed}/{len(reports)}", failed=failed)
    return SuiteOutcome(reports, skipped)


def record_failure(out: Path, task: Task, err: BaseException) -> dict[str, Any]:
    """A failed task's stand-in report (not `report.json`, so `resume` runs the task again)."""
    why = f"{type(err).__name__}: {err}"[:1000]
    report = {"task_id": task.task_id, "instruction": task.instruction, "embodiment": task.embodiment,
              "category": task.category, "passed": False, "iterations": 0, "best_iteration": None,
              "stopped": f"backend_failed: {why}", "scores": None, "mean": None, "generator": None,
              "video": None, "fps": None, "facts": {}, "history": [], "error": why}
    folder = task_dir(out, task)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / ERROR, report)
    return report
