"""Rehearsal in the MuJoCo world: the expert planner drives the route the prompt's motion plan asks
for (speed, clearance margin, stopping distance, seed), and the head camera renders it.

This is the paper's "digital rehearsal" made literal for sim tasks: refinements really change the
clip (a wider clearance moves the route away from the obstacle), and the render comes with ground
truth (collision, goal reached) against which the judge's verdicts can be checked.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from stage1_agent.records import Prompt, Task, Video


def _rehearsal_module() -> Any | None:
    try:
        return importlib.import_module("lerobot_flowdit.envs.rehearsal")
    except ImportError:
        return None


def sim_available() -> bool:
    return _rehearsal_module() is not None


class SimRehearsalGenerator:
    name = "sim"

    def __init__(self, fps: int | None = None, hold_s: float = 1.0) -> None:
        from lerobot_flowdit.schema import FPS

        self.fps = fps or FPS
        self.hold_s = hold_s  # rest appended when the plan stops, so the clip shows the stop itself

    def supports(self, task: Task) -> bool:
        return task.sim_task is not None and sim_available()

    def planner_kwargs(self, prompt: Prompt, seed: int) -> dict[str, Any]:
        """Motion plan -> expert-planner parameters (None leaves the planner's own default)."""
        plan = prompt.motion
        return {
            "speed_scale": float(np.clip(plan.speed_scale, 0.2, 2.0)),
            "clearance": plan.clearance_m,
            "stop_distance": plan.stop_distance_m,
            "seed": int(seed),
        }

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video:
        rehearsal = _rehearsal_module()
        if rehearsal is None or task.sim_task is None:
            raise RuntimeError("the sim generator needs lerobot_flowdit.envs.rehearsal and a sim task")
        kwargs = self.planner_kwargs(prompt, seed)
        commands = np.asarray(rehearsal.plan_route(task.sim_task, **kwargs), dtype=np.float32).reshape(-1, 3)
        if prompt.motion.stop and self.hold_s > 0:
            commands = np.concatenate([commands, np.zeros((int(round(self.hold_s * self.fps)), 3), np.float32)])
        render = rehearsal.render_route(task.sim_task, commands)
        frames = np.asarray(render.frames, dtype=np.uint8)
        info = {
            "kind": "sim_rehearsal",
            "planner": {k: v for k, v in kwargs.items()},
            "collided": bool(render.collided),
            "reached_goal": bool(render.reached_goal),
            "success": bool(render.success),
            "min_clearance": float(render.min_clearance),
            "poses": np.asarray(render.poses).tolist(),
            "max_speed_fraction": float(np.abs(commands).max()) if commands.size else 0.0,
        }
        return Video(frames=frames, fps=self.fps, generator=self.name, info=info, commands=commands)
