"""Rehearsal in the MuJoCo world: the planner drives the route the prompt's motion plan asks for
(goal offset and turn estimated from I_0, speed, clearance margin, stopping distance, seed), and the
head camera renders it.

This is the paper's "digital rehearsal" made literal for sim tasks. By default (`goal="plan"`) the
route ends where the *plan* says the goal is, never at the task's true goal: imagination is grounded
in what Stage I knows (instruction + I_0), like a real video generator, so first attempts can be
wrong and refinements really change the clip. The planner still avoids the scene's obstacles (that
is physics, which a rehearsal legitimately provides). `goal="true"` (registry name `sim-expert`)
keeps the old privileged behaviour for comparison only. The render comes with ground truth
(collision, true goal reached) used to check the judge, never inside the loop.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import replace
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

    def __init__(self, fps: int | None = None, hold_s: float = 1.0, goal: str = "plan") -> None:
        from lerobot_flowdit.schema import FPS

        if goal not in ("plan", "true"):
            raise ValueError(f"goal must be 'plan' (grounded) or 'true' (privileged expert), got {goal!r}")
        self.fps = fps or FPS
        self.hold_s = hold_s  # rest appended when the plan stops, so the clip shows the stop itself
        self.goal = goal

    def planned_task(self, nav_task: Any, prompt: Prompt) -> Any:
        """The sim task with its goal replaced by the plan's estimate (start frame -> world)."""
        plan = prompt.motion
        if self.goal == "true" or plan.goal_forward_m is None or plan.goal_left_m is None:
            return nav_task
        x, y, _, yaw = nav_task.start_pose
        c, s = math.cos(yaw), math.sin(yaw)
        gx = x + c * plan.goal_forward_m - s * plan.goal_left_m
        gy = y + s * plan.goal_forward_m + c * plan.goal_left_m
        gx, gy = _reachable(nav_task, (x, y), (gx, gy))
        goal = nav_task.goal
        yaw_goal = None
        if math.hypot(plan.goal_forward_m, plan.goal_left_m) < 1e-6 and plan.turn_deg:
            yaw_goal = math.atan2(math.sin(yaw + math.radians(plan.turn_deg)), math.cos(yaw + math.radians(plan.turn_deg)))
        return replace(nav_task, goal=replace(goal, position=(float(gx), float(gy)), yaw=yaw_goal))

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
        planned = self.planned_task(task.sim_task, prompt)
        commands = np.asarray(rehearsal.plan_route(planned, **kwargs), dtype=np.float32).reshape(-1, 3)
        if prompt.motion.stop and self.hold_s > 0:
            commands = np.concatenate([commands, np.zeros((int(round(self.hold_s * self.fps)), 3), np.float32)])
        render = rehearsal.render_route(task.sim_task, commands)
        frames = np.asarray(render.frames, dtype=np.uint8)
        info = {
            "kind": "sim_rehearsal",
            "planner": {**kwargs, "goal": self.goal, "goal_xy": [float(v) for v in planned.goal.position],
                        "goal_yaw": planned.goal.yaw},
            "collided": bool(render.collided),
            "reached_goal": bool(render.reached_goal),
            "success": bool(render.success),
            "min_clearance": float(render.min_clearance),
            "poses": np.asarray(render.poses).tolist(),
            "max_speed_fraction": float(np.abs(commands).max()) if commands.size else 0.0,
        }
        return Video(frames=frames, fps=self.fps, generator=self.name, info=info, commands=commands)


class ExpertRehearsalGenerator(SimRehearsalGenerator):
    """The privileged rehearsal: the expert drives to the task's TRUE goal. Comparison only."""

    name = "sim-expert"

    def __init__(self, fps: int | None = None, hold_s: float = 1.0) -> None:
        super().__init__(fps=fps, hold_s=hold_s, goal="true")


def _reachable(nav_task: Any, start: tuple[float, float], goal: tuple[float, float]) -> tuple[float, float]:
    """Pull an estimated goal that lies inside a wall or obstacle back toward the start until free.

    A monocular estimate can land behind a shelf face; a planner asked to go there would give up and
    drive straight at it, so the rehearsal stops at the nearest free point on the way instead.
    """
    from lerobot_flowdit.envs.embodiments import get_embodiment
    from lerobot_flowdit.envs.planning import build_grid

    grid = build_grid(nav_task.scene(), get_embodiment(nav_task.embodiment).radius + 0.05)
    s, g = np.asarray(start, float), np.asarray(goal, float)
    for t in np.linspace(1.0, 0.0, 41):
        p = s + t * (g - s)
        if grid.clearance_at(p) >= grid.inflate:
            return float(p[0]), float(p[1])
    return float(s[0]), float(s[1])
