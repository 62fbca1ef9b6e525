"""How far the flow's yaw reads a turn in place, against the simulator's own heading, on TRAINING scenes.

    .venv/bin/python benchmarks/flow_yaw_scale.py [--tasks 8] [--embodiments g1,wheeled]

A head camera mounted ahead of the turning axis also moves sideways while the robot turns, and the parallax
of that motion reads as extra yaw (more in a near-walled room). The median ratio per embodiment printed here
is the calibration `stage1_agent.flow.YAW_SCALE` divides by; it is measured on training scenes only, and
the val and test suites are then judged with it. Prints one row per clip and the median.
"""

from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from actionnav.envs.tasks import make_task_suite  # noqa: E402
from stage1_agent.flow import measure_clip  # noqa: E402
from stage1_agent.generators.sim import SimRehearsalGenerator  # noqa: E402
from stage1_agent.kinematics import limits_for  # noqa: E402
from stage1_agent.records import MotionPlan, Prompt  # noqa: E402
from stage1_agent.tasks import task_from_nav  # noqa: E402

TURNS_DEG = (90.0, -150.0)


def ratios(embodiment: str, n_tasks: int) -> list[tuple[str, float, float]]:
    """(task id, true turn deg, flow's raw turn deg) for turns in place from the first training tasks' starts."""
    gen = SimRehearsalGenerator()
    out = []
    for nav in make_task_suite(embodiment, "train")[:n_tasks]:
        task = task_from_nav(nav)
        for turn in TURNS_DEG:
            plan = MotionPlan(forward=0.0, turn_deg=turn, goal_forward_m=0.0, goal_left_m=0.0)
            video = gen.generate(task, Prompt("turn in place", motion=plan, generator="sim"), seed=0)
            poses = np.asarray(video.info["poses"])
            true = math.degrees(float(np.unwrap(poses[:, 3])[-1] - poses[0, 3]))
            flow = measure_clip(video.frames, video.fps, limits_for(embodiment).fovy_deg, yaw_scale=1.0)
            out.append((str(nav.task_id), true, math.degrees(float(flow.series("yaw").sum()))))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", type=int, default=8, help="training tasks per embodiment (two turns each)")
    ap.add_argument("--embodiments", default="g1,wheeled")
    args = ap.parse_args(argv)
    print("| embodiment | task | true turn (deg) | flow turn (deg) | flow / true |\n|---|---|---:|---:|---:|")
    medians = {}
    for emb in args.embodiments.split(","):
        rows = ratios(emb, args.tasks)
        for tid, true, flow in rows:
            print(f"| {emb} | {tid} | {true:+.1f} | {flow:+.1f} | {flow / true:.3f} |", flush=True)
        medians[emb] = float(np.median([flow / true for _, true, flow in rows]))
    for emb, m in medians.items():
        print(f"{emb}: median flow / true = {m:.3f}")


if __name__ == "__main__":
    main()
