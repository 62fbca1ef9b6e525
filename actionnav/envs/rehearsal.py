"""Expert rehearsals for Stage I: plan a route under given planner settings, render it in MuJoCo.

`plan_route` runs the expert closed-loop in physics only (fast) and returns the commands it issued;
MuJoCo is deterministic, so `render_route` replaying those commands open-loop from the same start
reproduces the same trajectory, now with first-person frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.episode import EpisodeMonitor
from actionnav.envs.expert import ExpertParams, KnownMap, plan_via_route, run_expert
from actionnav.envs.planning import box_distance
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import NavTask


@dataclass
class RouteRender:
    """A rendered execution of a command sequence."""

    frames: np.ndarray  # (N+1, 224, 224, 3) uint8, frame 0 = start view
    poses: np.ndarray  # (N+1, 4) [x, y, z, yaw]
    collided: bool
    reached_goal: bool  # final pose inside the goal region
    success: bool  # task success rule (goal region + stable stop + no collision)
    min_clearance: float  # m, smallest gap between the robot body and any solid obstacle


def plan_route(task: NavTask, *, speed_scale: float = 1.0, clearance: float | None = None,
               stop_distance: float | None = None, seed: int = 0, known_map: KnownMap | None = None,
               via: tuple[float, float] | None = None) -> np.ndarray:
    """The expert's normalised (N, 3) command sequence for `task` under these planner settings, planned on
    `known_map` (default: the true scene), through the world point `via` first when given, and driven in
    the true physics."""
    params = ExpertParams(speed_scale=speed_scale, clearance=clearance, stop_distance=stop_distance, seed=seed)
    route = None if via is None else plan_via_route(task, get_embodiment(task.embodiment), params, via, known_map)
    return run_expert(task, params, known_map=known_map, route=route).commands


def render_route(task: NavTask, commands: np.ndarray, sim: NavSim | None = None) -> RouteRender:
    """Execute `commands` (N, 3) from the task's start in MuJoCo and render every step."""
    emb = get_embodiment(task.embodiment)
    sim = sim or NavSim(task.scene(), emb, task.start_pose)
    sim.reset()
    monitor = EpisodeMonitor(task.goal)
    monitor.start(sim.pose)
    frames = [sim.render()]
    for cmd in np.asarray(commands, dtype=np.float64).reshape(-1, 3):
        info = sim.step(cmd)
        monitor.update(sim.pose, info.body_velocity, info.collided, info.contact_geom)
        frames.append(sim.render())
    poses = np.array(monitor.poses)
    clearance = float(np.min(box_distance(task.scene(), poses[:, :2])) - emb.radius)
    return RouteRender(
        frames=np.stack(frames).astype(np.uint8),
        poses=poses,
        collided=monitor.collided,
        reached_goal=monitor.reached_goal,
        success=monitor.success,
        min_clearance=clearance,
    )

