"""Privileged expert: planned route over free space + a velocity-tracking controller.

The controller sees the true pose and tracks the smoothed route with a speed profile that respects the
embodiment's limits (holonomic for the G1, forward+yaw for the wheeled base and the drone, whose second
channel is the climb rate). Because it re-finds its place on the route every step, it also recovers
from injected drift, which is what makes its labels useful corrective demonstrations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from actionnav.envs.embodiments import Embodiment, get_embodiment
from actionnav.envs.episode import EpisodeMonitor
from actionnav.envs.planning import (
    OccupancyGrid,
    build_grid,
    cell_cost,
    cost_to_go,
    UNKNOWN_COST,
    descend,
    path_length,
    plan_path,
    resample,
    shortcut,
)
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import PLANNER_CLEARANCE, NavTask
from actionnav.geometry import wrap_angle

KnownMap = Callable[[float], OccupancyGrid]  # inflate (m) -> the grid a planner may use (may have a `squeeze`)
CRUISE_FRACTION = 0.8  # expert cruises at this fraction of each limit (room for corrections)
SQUEEZE_UNSEEN_M = 1.0  # a partial-map route crossing more unseen ground than this tries squeezes: a tighter clearance ...
SQUEEZE_CLEARANCE_M = 0.05  # ... of this (beyond the radius) ...
SQUEEZE_PENALTY_M = 1.0  # ... and takes it when shorter by more than this (unseen metres weighted)


@dataclass(frozen=True)
class ExpertParams:
    """Planner/controller knobs (Stage I varies them to get alternative rehearsals)."""

    speed_scale: float = 1.0  # multiplies the cruise speed
    turn_scale: float = 1.0  # multiplies the cruise yaw rate
    clearance: float | None = None  # m beyond the robot radius; None: PLANNER_CLEARANCE
    stop_distance: float | None = None  # m short of the goal centre where it stops; None: 0
    seed: int = 0  # 0: canonical route; others: slightly perturbed cell costs -> alternative routes


@dataclass(frozen=True)
class Perturbation:
    """Drift injected for a window of steps: added to the executed command, not to the label."""

    start: int
    duration: int
    offset: tuple[float, float, float]  # normalised (vx, vy, omega) added while active

    def active(self, step: int) -> bool:
        return self.start <= step < self.start + self.duration


@dataclass
class ExpertRollout:
    """Result of running the expert in physics (no rendering)."""

    commands: np.ndarray  # (N, 3) normalised commands executed
    labels: np.ndarray  # (N, 3) the expert's own decision at each step (== commands when unperturbed)
    poses: np.ndarray  # (N+1, 4)
    success: bool
    collided: bool
    route: np.ndarray  # (M, 2) planned route
    perturbed_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


def plan_task_route(task: NavTask, emb: Embodiment, params: ExpertParams,
                    known_map: KnownMap | None = None) -> tuple[np.ndarray, OccupancyGrid]:
    """Smoothed (M, 2) route from the task's start to its goal centre, planned on `known_map(inflate)`
    (default: the whole scene, which the expert knows)."""
    known_map = known_map or (lambda inflate: build_grid(task.scene(), inflate))
    clearance = PLANNER_CLEARANCE if params.clearance is None else params.clearance
    grid = known_map(emb.radius + clearance)
    start, goal = np.array(task.start_pose[:2]), np.array(task.goal.position)
    noise = None
    if params.seed:
        noise = np.random.default_rng(params.seed).uniform(0.0, 0.6, grid.shape)
    cost = cell_cost(grid, noise=noise)
    if params.seed and not np.allclose(start, goal):
        field = cost_to_go(grid, goal, cost)
        raw = descend(grid, field, start)
        route = None if raw is None else resample(shortcut(grid, np.concatenate([start[None], raw, goal[None]])))
    else:
        route = plan_path(grid, start, goal, cost)
    if route is None:  # the robot cannot get there with this clearance: try the bare radius
        route = plan_path(known_map(emb.radius + 0.02), start, goal)
    elif grid.unknown is not None and grid.unknown_length(route) > SQUEEZE_UNSEEN_M:
        # On a partial map a detour through what was never seen is a guess; a seen gap that only a tighter
        # clearance passes is not, nor one that the map's shallower guess of the unseen backs opens
        # (`known_map.squeeze(inflate)` where the map has one, e.g. objects assumed less deep).
        squeeze = getattr(known_map, "squeeze", None)
        tights = [known_map(emb.radius + SQUEEZE_CLEARANCE_M)]
        if squeeze is not None:
            tights = [squeeze(grid.inflate), squeeze(emb.radius + SQUEEZE_CLEARANCE_M), *tights]
        best = _weighted(grid, route) - SQUEEZE_PENALTY_M
        for tight in tights:
            squeezed = plan_path(tight, start, goal, cell_cost(tight))
            if squeezed is not None and _weighted(tight, squeezed) < best:
                route, grid, best = squeezed, tight, _weighted(tight, squeezed)
    if route is None:
        route = np.stack([start, goal])
    return route, grid


def _weighted(grid: OccupancyGrid, route: np.ndarray) -> float:
    """A route's length with its unseen metres counted at the unseen cost."""
    unseen = grid.unknown_length(route)
    return path_length(route) + (UNKNOWN_COST - 1.0) * unseen


def plan_via_route(task: NavTask, emb: Embodiment, params: ExpertParams, via_xy: tuple[float, float],
                   known_map: KnownMap | None = None) -> np.ndarray:
    """(M, 2) route from the task's start through the world point `via_xy` to its goal: two planned legs."""
    via = (float(via_xy[0]), float(via_xy[1]))
    first = replace(task, goal=replace(task.goal, position=via, yaw=None))
    second = replace(task, start_pose=(via[0], via[1], *task.start_pose[2:]))
    legs = [plan_task_route(leg, emb, params, known_map)[0] for leg in (first, second)]
    return resample(np.concatenate([legs[0], legs[1][1:]]))


class ExpertController:
    """Pure-pursuit style tracking of the route with a braking speed profile."""

    def __init__(self, task: NavTask, params: ExpertParams = ExpertParams(), route: np.ndarray | None = None,
                 known_map: KnownMap | None = None) -> None:
        self.task = task
        self.emb = get_embodiment(task.embodiment)
        self.params = params
        self.route = route if route is not None else plan_task_route(task, self.emb, params, known_map)[0]
        seg = np.linalg.norm(np.diff(self.route, axis=0), axis=1) if len(self.route) > 1 else np.zeros(0)
        self.arc = np.concatenate([[0.0], np.cumsum(seg)])  # (M,) arclength
        self.length = float(self.arc[-1])
        self.stop_at = max(0.0, self.length - (params.stop_distance or 0.0))
        self.progress = 0
        self.z0 = task.start_pose[2]

    def _locate(self, xy: np.ndarray) -> int:
        """Nearest route index, searched forward from the last one (falls back to global when lost)."""
        lo, hi = self.progress, min(len(self.route), self.progress + 60)
        d = np.linalg.norm(self.route[lo:hi] - xy[None], axis=1)
        k = lo + int(np.argmin(d))
        if d.min() > 0.8:
            k = int(np.argmin(np.linalg.norm(self.route - xy[None], axis=1)))
        self.progress = max(self.progress, k) if d.min() <= 0.8 else k
        return self.progress

    def command(self, pose: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Normalised (3,) command for the current pose and measured body velocity."""
        emb, goal = self.emb, self.task.goal
        xy, yaw = pose[:2], pose[3]
        k = self._locate(xy)
        remaining = max(0.0, self.stop_at - self.arc[k])
        end = self.route[int(np.searchsorted(self.arc, self.stop_at, side="left").clip(0, len(self.route) - 1))]
        to_end = float(np.linalg.norm(end - xy))
        cruise = CRUISE_FRACTION * self.params.speed_scale
        vx_c, om_c = cruise * emb.vx_max, min(1.0, CRUISE_FRACTION * self.params.turn_scale) * emb.omega_max
        physical = np.zeros(3)

        arrived = remaining < 0.15 and to_end < max(0.12, 0.3 * goal.radius)
        if not arrived:
            # Brake so that the rate-limited command reaches zero at the stop point; the servo lag
            # (speed * tau) is distance already committed.
            speed = float(np.hypot(velocity[0], velocity[1] if emb.vy_mode == "lateral" else 0.0))
            left = remaining + to_end * (remaining < 0.3) - speed * emb.servo_tau - 0.05
            brake = math.sqrt(2.0 * 0.5 * emb.accel_max * max(left, 0.0))
            v = min(vx_c, brake + 0.05)
            look = 0.3 + 0.4 * max(speed, 0.2)  # short lookahead: little corner cutting
            j = int(np.searchsorted(self.arc, min(self.arc[k] + look, self.stop_at)))
            target = self.route[min(j, len(self.route) - 1)]
            if remaining < look:
                target = end
            # Slow down ahead of sharp bends.
            j2 = int(np.searchsorted(self.arc, min(self.arc[k] + 1.0, self.length)))
            bend = abs(_heading(self.route, min(j2, len(self.route) - 2)) - _heading(self.route, min(k, len(self.route) - 2)))
            bend = abs(wrap_angle(bend))
            v *= max(0.3, 1.0 - 1.3 * bend / math.pi)
            d = target - xy
            bearing = math.atan2(d[1], d[0]) if np.linalg.norm(d) > 1e-6 else yaw
            err = wrap_angle(bearing - yaw)
            if emb.vy_mode == "lateral":
                # Holonomic: move along the route, turn the body toward it as we go.
                v *= max(0.3, math.cos(min(abs(err), math.pi / 2)))
                wx, wy = v * math.cos(bearing), v * math.sin(bearing)
                c, s = math.cos(yaw), math.sin(yaw)
                bx, by = c * wx + s * wy, -s * wx + c * wy
                scale = min(1.0, emb.vx_max * cruise / max(abs(bx), 1e-9), emb.vy_max * cruise / max(abs(by), 1e-9))
                physical[0], physical[1] = bx * scale, by * scale
                physical[2] = float(np.clip(2.0 * err, -om_c, om_c))
            else:
                # Forward + yaw only: turn on the spot when badly misaligned.
                physical[0] = v * max(0.0, math.cos(err)) ** 2 if abs(err) < math.radians(60) else 0.0
                physical[2] = float(np.clip(2.5 * err, -om_c, om_c))
        elif goal.yaw is not None:
            err = wrap_angle(goal.yaw - yaw)
            if abs(err) > math.radians(4):
                physical[2] = float(np.clip(2.0 * err, -om_c, om_c))
                physical[2] = math.copysign(max(abs(physical[2]), 0.15), physical[2])

        if emb.vy_mode == "climb":
            z_goal = goal.altitude if goal.altitude is not None else self.z0
            frac = 1.0 if self.length < 0.5 else min(1.0, self.arc[k] / (0.6 * self.length))
            z_ref = self.z0 + (z_goal - self.z0) * frac
            physical[1] = float(np.clip(1.5 * (z_ref - pose[2]), -CRUISE_FRACTION * emb.vy_max, CRUISE_FRACTION * emb.vy_max))
            if abs(z_goal - pose[2]) < 0.03 and arrived:
                physical[1] = 0.0
        return emb.to_normalised(physical)


def _heading(route: np.ndarray, i: int) -> float:
    if len(route) < 2:
        return 0.0
    i = min(max(i, 0), len(route) - 2)
    d = route[i + 1] - route[i]
    return math.atan2(d[1], d[0])


def run_expert(task: NavTask, params: ExpertParams = ExpertParams(), perturbations: tuple[Perturbation, ...] = (),
               sim: NavSim | None = None, max_steps: int | None = None,
               known_map: KnownMap | None = None, route: np.ndarray | None = None) -> ExpertRollout:
    """Drive the task with the expert in physics until success (or the step limit); the route (unless given)
    is planned on `known_map` (default: the whole scene) and driven in the true physics."""
    emb = get_embodiment(task.embodiment)
    controller = ExpertController(task, params, route=route, known_map=known_map)
    sim = sim or NavSim(task.scene(), emb, task.start_pose)
    sim.reset()
    monitor = EpisodeMonitor(task.goal)
    monitor.start(sim.pose)
    velocity = np.zeros(3)
    commands, labels, flags = [], [], []
    for step in range(max_steps or task.max_steps):
        label = controller.command(sim.pose, velocity)
        executed = label.copy()
        active = [p for p in perturbations if p.active(step)]
        for p in active:
            executed = np.clip(executed + np.asarray(p.offset), -1.0, 1.0)
        info = sim.step(executed)
        velocity = info.body_velocity
        monitor.update(sim.pose, velocity, info.collided, info.contact_geom)
        commands.append(executed)
        labels.append(label)
        flags.append(bool(active))
        if monitor.success or monitor.collided:
            break
    return ExpertRollout(
        commands=np.array(commands, dtype=np.float32).reshape(-1, 3),
        labels=np.array(labels, dtype=np.float32).reshape(-1, 3),
        poses=np.array(monitor.poses),
        success=monitor.success,
        collided=monitor.collided,
        route=controller.route,
        perturbed_steps=np.array(flags, dtype=bool),
    )


