"""Simulated frames per second (physics + 224x224 rendering) on this machine.

    python -m actionnav.envs.benchmark --embodiment g1 --tasks 10
"""

from __future__ import annotations

import argparse
import time

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.expert import run_expert
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import make_task_suite


def measure(embodiment: str, n_tasks: int) -> dict[str, float]:
    """Replay expert commands of `n_tasks` val tasks with rendering; time only step + render."""
    tasks = make_task_suite(embodiment, "val")[:n_tasks]
    frames, physics_s, render_s = 0, 0.0, 0.0
    for task in tasks:
        commands = run_expert(task).commands
        sim = NavSim(task.scene(), get_embodiment(embodiment), task.start_pose)
        sim.render()  # renderer creation (EGL context) is not per-frame work
        for cmd in commands:
            t0 = time.perf_counter()
            sim.step(cmd)
            t1 = time.perf_counter()
            sim.render()
            t2 = time.perf_counter()
            physics_s, render_s, frames = physics_s + t1 - t0, render_s + t2 - t1, frames + 1
        sim.close()
    return {"frames": frames, "fps": frames / (physics_s + render_s), "physics_ms": 1e3 * physics_s / frames,
            "render_ms": 1e3 * render_s / frames}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--embodiment", default="g1")
    ap.add_argument("--tasks", type=int, default=10)
    a = ap.parse_args()
    r = measure(a.embodiment, a.tasks)
    print(f"{a.embodiment}: {r['frames']} frames, {r['fps']:.1f} frames/s "
          f"(physics {r['physics_ms']:.2f} ms + render {r['render_ms']:.2f} ms per 10 Hz step, 224x224)")


if __name__ == "__main__":
    main()
