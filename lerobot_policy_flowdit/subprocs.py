"""Running LeRobot's own entry points (lerobot-train, lerobot-eval) as logged subprocesses."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path


def say(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True)


def entry_point(name: str) -> str:
    """The console script `name` of the running interpreter's environment."""
    return str(Path(sys.executable).with_name(name))


def cores_each(processes: int) -> str:
    """The thread count that gives each of `processes` concurrent children an equal share of the cores, and
    never more than an `OMP_NUM_THREADS` the caller set (a job beside others asks for fewer threads that way;
    more threads than cores slow every torch process on the machine many times over)."""
    share = max(1, (os.cpu_count() or 1) // max(1, processes))
    asked = os.environ.get("OMP_NUM_THREADS", "")
    return str(min(share, int(asked)) if asked.isdigit() and int(asked) >= 1 else share)


@contextlib.contextmanager
def thread_limit(threads: str) -> Iterator[None]:
    """OMP/MKL thread counts for the child processes started inside (restored afterwards)."""
    keys = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: threads for k in keys})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_logged(cmd: list[str], log_file: Path, append: bool = False) -> float:
    """Run `cmd` with its output in `log_file` (after what it holds with `append`); return seconds taken;
    raise with the log's tail on failure."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1",
           "WANDB_MODE": "disabled"}
    log_file.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with log_file.open("a" if append else "w") as fh:
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
    if proc.returncode:
        tail = "".join(log_file.read_text().splitlines(keepends=True)[-25:])
        raise RuntimeError(f"{' '.join(cmd[:3])} ... failed (exit {proc.returncode}); see {log_file}:\n{tail}")
    return time.perf_counter() - start


def train_resumable(run: Path, steps: int, fresh: list[str], log: Path, save_every: int, label: str) -> Path:
    """The final checkpoint of a `lerobot-train` run of `steps` in `run`: trained, or resumed after an interruption.

    `fresh` is the run's lerobot-train flags, less the ones this sets (steps, save frequency, output dir).
    A finished run is returned as it is; one with a saved checkpoint resumes from it (`--resume=true`);
    one that died before its first checkpoint starts again. The crash-recovery checkpoints are removed
    once the last step is saved. `label` names the run in the progress line.
    """
    ckpt = run / "checkpoints" / f"{steps:06d}" / "pretrained_model"
    if (ckpt / "model.safetensors").exists():
        return ckpt
    last = run / "checkpoints" / "last" / "pretrained_model"
    resumed = (last / "train_config.json").exists() and _saved_steps(last / "train_config.json") == steps
    if resumed:
        cmd = [entry_point("lerobot-train"), f"--config_path={last / 'train_config.json'}", "--resume=true"]
    else:
        if run.exists():
            shutil.rmtree(run)
        cmd = [entry_point("lerobot-train"), *fresh, f"--steps={steps}",
               f"--save_freq={min(save_every, steps)}", f"--output_dir={run}"]
    say(f"lerobot-train {label}: {steps} steps{' (resumed)' if resumed else ''}")
    run_logged(cmd, log, append=resumed)  # a resumed run keeps the log of the one that died
    if not (ckpt / "model.safetensors").exists():
        raise RuntimeError(f"lerobot-train in {run} ended without the checkpoint of step {steps} ({ckpt}); see {log}")
    for path in (run / "checkpoints").glob("[0-9]*"):
        if path.name != f"{steps:06d}":
            shutil.rmtree(path)
    return ckpt


def _saved_steps(train_config: Path) -> int | None:
    """The step count a saved lerobot-train config was run for (None if unreadable): a run folder reused for
    another count (another batch size at the same sample budget, say) starts again instead of resuming."""
    try:
        return int(json.loads(train_config.read_text())["steps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
