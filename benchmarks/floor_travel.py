"""How far the floor's flow says a clip travelled, against the rehearsal's true path, on training-split scenes.

The pixels-only judge measures a clip's path length from the floor's vertical flow (`flow.measure_clip` with
the camera's height and pitch). Dense flow under-reads fast near-floor motion, so the reading carries a gain
(`flow.FLOOR_GAIN`); this script prints, per task and overall, the ratio of the gained reading to the true path
length of sim rehearsals driven to each task's true goal (training scenes only: it is a calibration):

    MUJOCO_GL=egl .venv/bin/python benchmarks/floor_travel.py --tasks 4
"""

from __future__ import annotations

import argparse
import math
import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    from actionnav.envs.tasks import make_task_suite
    from stage1_agent.flow import FLOOR_GAIN, measure_clip
    from stage1_agent.generators.sim import SimRehearsalGenerator
    from stage1_agent.perception import camera_for
    from stage1_agent.records import MotionPlan, Prompt
    from stage1_agent.tasks import task_from_nav

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=4, help="tasks per moving category")
    ap.add_argument("--embodiment", default="g1", choices=("g1", "wheeled"))
    args = ap.parse_args()
    gen = SimRehearsalGenerator()
    cam = camera_for(args.embodiment)
    ratios = []
    print("| task | true path (m) | floor reading (m) | ratio |\n|---|---:|---:|---:|")
    for nav in make_task_suite(args.embodiment, "train"):
        if nav.category == "turning" or sum(1 for r in ratios if r[0] == nav.category) >= args.tasks:
            continue
        x, y, _, yaw = nav.start_pose
        c, s = math.cos(yaw), math.sin(yaw)
        gx, gy = nav.goal.position[0] - x, nav.goal.position[1] - y
        plan = MotionPlan(goal_forward_m=c * gx + s * gy, goal_left_m=-s * gx + c * gy)
        video = gen.generate(task_from_nav(nav, with_image=False), Prompt("", motion=plan), seed=0)
        flow = measure_clip(video.frames, video.fps, cam.fovy_deg, camera=(cam.height_m, cam.pitch_deg))
        reading = float(np.nansum(flow.series("floor_speed")))
        poses = np.asarray(video.info["poses"])
        truth = float(np.sum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)))
        if truth < 1.0:
            continue
        ratios.append((nav.category, reading / truth))
        print(f"| {nav.task_id} | {truth:.2f} | {reading:.2f} | {reading / truth:.2f} |")
    r = np.array([v for _, v in ratios])
    print(f"\nFLOOR_GAIN {FLOOR_GAIN}: reading / truth median {np.median(r):.2f}, mean {r.mean():.2f}, "
          f"spread (p10-p90) {np.percentile(r, 10):.2f}-{np.percentile(r, 90):.2f} over {len(r)} clips")


if __name__ == "__main__":
    main()
