"""Running LeRobot's own entry points (lerobot-train, lerobot-eval) as logged subprocesses."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path


def say(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True)


def entry_point(name: str) -> str:
    """The console script `name` of the running interpreter's environment."""
    return str(Path(sys.executable).with_name(name))


def run_logged(cmd: list[str], log_file: Path) -> float:
    """Run `cmd` with its output in `log_file`; return seconds taken; raise with the log's tail on failure."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1",
           "WANDB_MODE": "disabled"}
    log_file.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with log_file.open("w") as fh:
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
    if proc.returncode:
        tail = "".join(log_file.read_text().splitlines(keepends=True)[-25:])
        raise RuntimeError(f"{' '.join(cmd[:3])} ... failed (exit {proc.returncode}); see {log_file}:\n{tail}")
    return time.perf_counter() - start
