"""Rehearsal in the MuJoCo world: the planner drives the route the prompt's motion plan asks for
(goal offset and turn estimated from I_0, speed, clearance margin, stopping distance, seed), and the
head camera renders it.

This is the paper's "digital rehearsal" made literal for sim tasks, and it sees what a video generator
sees: the first frame and the prompt. `sim` (the default) plans on the obstacles the first frame shows
(its depth, standing in for monocular depth; unseen space costs more than seen floor, `envs/first_view.py`) and ends the
route where the *plan* puts the goal; a plan with no goal fails the attempt as `ungrounded_plan`. The
route is then driven in the true physics, so an obstacle the first view hid is really met.

The privileged modes carry `oracle` in their names, and every report made with them says so:
`sim-oracle` plans on the whole true map (the plan's goal), `sim-oracle-goal` drives to the task's true
goal. The render comes with physics facts (collision, clearance, camera path) and the truth (true goal
reached), which judges read only where their mode says (docs/stage1.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.expert import KnownMap
from actionnav.envs.first_view import SHADOW_M, SHALLOW_SHADOW_M, FirstView, first_view_grid, first_views
from actionnav.envs.planning import OccupancyGrid, build_grid
from actionnav.envs.rehearsal import plan_route, render_route
from actionnav.envs.tasks import PLANNER_CLEARANCE, NavTask
from actionnav.schema import FPS
from stage1_agent.records import GenerationFailed, MotionPlan, Prompt, Task, Video

WORLDS = ("first_view", "oracle")  # what the route is planned on: the first frame's obstacles, or the true map
GOALS = ("plan", "oracle")  # where it ends: the plan's goal estimate, or the task's true goal
UNGROUNDED = "ungrounded_plan"
GOAL_SHIFT_M = 1.5  # how far a goal inside a known obstacle may move to the nearest free spot


@dataclass(frozen=True)
class FirstViewMap:
    """inflate -> the grid of what I_0 shows; `squeeze` is the planner's second guess where the first closes the
    way: every seen object only SHALLOW_SHADOW_M deep (a pallet seen end on), its seen faces the same."""

    task: NavTask
    view: FirstView
    shallow: FirstView

    def __call__(self, inflate: float) -> OccupancyGrid:
        return first_view_grid(self.task, inflate, view=self.view)

    def squeeze(self, inflate: float) -> OccupancyGrid:
        return first_view_grid(self.task, inflate, view=self.shallow)


class SimRehearsalGenerator:
    name = "sim"

    def __init__(self, fps: int | None = None, hold_s: float = 1.0, world: str = "first_view", goal: str = "plan") -> None:
        if world not in WORLDS or goal not in GOALS:
            raise ValueError(f"world must be one of {WORLDS} and goal one of {GOALS}, got {world!r}, {goal!r}")
        if goal == "oracle" and world != "oracle":
            raise ValueError("the true goal comes only with the oracle world (registry name sim-oracle-goal)")
        self.fps = fps or FPS
        self.hold_s = hold_s  # rest appended when the plan stops, so the clip shows the stop itself
        self.world, self.goal = world, goal
        self._seen: dict[str, tuple[FirstView, FirstView]] = {}  # task id -> its first view, deep and shallow backs

    @property
    def oracle(self) -> bool:
        return self.world == "oracle" or self.goal == "oracle"

    def known_map(self, nav_task: NavTask, blocked: tuple[tuple[float, float], ...] = (),
                  passage: tuple[tuple[float, float], tuple[float, float]] | None = None,
                  seen: tuple[tuple[float, float], ...] = ()) -> KnownMap | None:
        """inflate -> the grid the route is planned on; None: the planner's own (the whole true scene).
        `blocked` (start frame) are points earlier clips were stopped at: each joins the map as a disc.
        `passage` (start frame, from, to) is a way the plan saw open (from where a look saw its goal, or into a
        way off I_0 shows): the shadows assumed behind seen faces are lifted along it (the faces stay).
        `seen` (start frame) are face points a clip's pixels showed: they join the map's seen faces."""
        if self.world == "oracle":
            return None
        key = str(nav_task.task_id)
        if key not in self._seen:
            self._seen = {key: first_views(nav_task, (SHADOW_M, SHALLOW_SHADOW_M))}

        def known(view: FirstView) -> FirstView:
            if seen:
                faces = np.asarray([_world(nav_task, p) for p in seen], np.float64)
                view = replace(view, points=np.concatenate([view.points[:view.faces], faces, view.points[view.faces:]]),
                               faces=view.faces + len(faces))
            if passage is not None:
                view = _open_passage(view, np.asarray(_world(nav_task, passage[0])), np.asarray(_world(nav_task, passage[1])))
            if blocked:
                discs = np.concatenate([_disc(_world(nav_task, b)) for b in blocked])
                view = replace(view, points=np.concatenate([view.points, discs]))
            return view

        return FirstViewMap(nav_task, *(known(v) for v in self._seen[key]))

    def planned_task(self, nav_task: NavTask, prompt: Prompt, known_map: KnownMap | None = None) -> NavTask:
        """The sim task with its goal replaced by the plan's estimate (start frame -> world)."""
        plan = prompt.motion
        if self.goal == "oracle":
            return nav_task
        if plan.goal_forward_m is None or plan.goal_left_m is None:
            raise GenerationFailed(UNGROUNDED, "the motion plan has no goal offset (goal_forward_m / goal_left_m) "
                                               "to drive to; the prompter must ground it in I_0")
        x, y, _, yaw = nav_task.start_pose
        margin = PLANNER_CLEARANCE if plan.clearance_m is None else plan.clearance_m
        gx, gy = _reachable(nav_task, (x, y), _world(nav_task, (plan.goal_forward_m, plan.goal_left_m)), known_map, margin)
        goal = nav_task.goal
        yaw_goal = None
        heading = plan.end_heading_deg
        if heading is None and math.hypot(plan.goal_forward_m, plan.goal_left_m) < 1e-6 and plan.turn_deg:
            heading = plan.turn_deg
        if heading is not None:
            yaw_goal = math.atan2(math.sin(yaw + math.radians(heading)), math.cos(yaw + math.radians(heading)))
        return replace(nav_task, goal=replace(goal, position=(float(gx), float(gy)), yaw=yaw_goal))

    def supports(self, task: Task) -> bool:
        return task.sim_task is not None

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
        if task.sim_task is None:
            raise RuntimeError(f"the sim generator rehearses sim tasks only; {task.task_id} is a photo task")
        kwargs = self.planner_kwargs(prompt, seed)
        plan = prompt.motion
        passage = None if plan.via_m is None or plan.goal_forward_m is None or plan.goal_left_m is None else \
            (tuple(plan.via_m), (plan.goal_forward_m, plan.goal_left_m))
        known_map = self.known_map(task.sim_task, (*plan.blocked_m, *side_fence(plan)), passage, plan.seen_m)
        planned = self.planned_task(task.sim_task, prompt, known_map)
        via = None if self.goal == "oracle" or prompt.motion.via_m is None else _world(task.sim_task, prompt.motion.via_m)
        commands = np.asarray(plan_route(planned, known_map=known_map, via=via, **kwargs), dtype=np.float32).reshape(-1, 3)
        if prompt.motion.stop and self.hold_s > 0:
            commands = np.concatenate([commands, np.zeros((int(round(self.hold_s * self.fps)), 3), np.float32)])
        render = render_route(task.sim_task, commands)
        frames = np.asarray(render.frames, dtype=np.uint8)
        info = {
            "kind": "sim_rehearsal",
            "planner": {**kwargs, "world": self.world, "goal": self.goal, "goal_xy": [float(v) for v in planned.goal.position],
                        "via_xy": None if via is None else [float(v) for v in via],
                        "goal_yaw": planned.goal.yaw},
            "collided": bool(render.collided),
            "reached_goal": bool(render.reached_goal),
            "success": bool(render.success),
            "min_clearance": float(render.min_clearance),
            "poses": np.asarray(render.poses).tolist(),
            "max_speed_fraction": float(np.abs(commands).max()) if commands.size else 0.0,
        }
        return Video(frames=frames, fps=self.fps, generator=self.name, info=info, commands=commands)


class OracleMapRehearsalGenerator(SimRehearsalGenerator):
    """Privileged: the route is planned on the whole true map (the plan's goal). Comparison only."""

    name = "sim-oracle"

    def __init__(self, fps: int | None = None, hold_s: float = 1.0) -> None:
        super().__init__(fps=fps, hold_s=hold_s, world="oracle")


class OracleGoalRehearsalGenerator(SimRehearsalGenerator):
    """Privileged: the expert drives to the task's TRUE goal on the true map. Comparison only."""

    name = "sim-oracle-goal"

    def __init__(self, fps: int | None = None, hold_s: float = 1.0) -> None:
        super().__init__(fps=fps, hold_s=hold_s, world="oracle", goal="oracle")


PASSAGE_M = 0.5  # shadows this close to a passage's line are lifted: the robot's radius and clearance, and a cell


def _open_passage(view: FirstView, a: np.ndarray, b: np.ndarray) -> FirstView:
    """`view` with the shadows within PASSAGE_M of the segment a-b (world) lifted and the segment seen."""
    ab = b - a
    shadows = view.points[view.faces:]
    t = np.clip(((shadows - a) @ ab) / max(float(ab @ ab), 1e-9), 0.0, 1.0)
    keep = np.linalg.norm(shadows - (a + t[:, None] * ab), axis=1) > PASSAGE_M
    line = a + np.linspace(0.0, 1.0, max(2, int(np.linalg.norm(ab) / 0.1) + 1))[:, None] * ab
    return replace(view, points=np.concatenate([view.points[:view.faces], shadows[keep]]), edges=int(keep[:view.edges].sum()),
                   seen=np.concatenate([view.seen, line]))


FENCE_M = 3.0  # how far out the side a route must not pass its obstacle on is closed


def side_fence(plan: MotionPlan) -> tuple[tuple[float, float], ...]:
    """Points (start frame) that close the side of the obstacle the words say the route does not pass on: a
    row of blocked discs from the obstacle's middle out to FENCE_M that way, the first one clear of the
    passing side. Empty when the plan names no side."""
    if not plan.pass_side or plan.passing_m is None:
        return ()
    f, left = plan.passing_m
    away = -float(np.sign(plan.pass_side))
    return tuple((f, round(left + away * d, 3)) for d in np.arange(BLOCK_RADIUS_M, FENCE_M + 1e-9, 0.2))


BLOCK_RADIUS_M = 0.3  # a blocked point stands for an obstacle this wide (a pallet's, a rack end's half width)


def _disc(center: tuple[float, float], radius: float = BLOCK_RADIUS_M, step: float = 0.1) -> np.ndarray:
    """(N, 2) points filling a disc: an obstacle the planner keeps its clearance from."""
    r = np.arange(-radius, radius + 1e-9, step)
    pts = np.stack(np.meshgrid(r, r), -1).reshape(-1, 2)
    return np.asarray(center, np.float64)[None] + pts[np.hypot(pts[:, 0], pts[:, 1]) <= radius + 1e-9]


def _world(nav_task: NavTask, offset: tuple[float, float]) -> tuple[float, float]:
    """A start-frame (forward, left) offset as a world point."""
    x, y, _, yaw = nav_task.start_pose
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * offset[0] - s * offset[1], y + s * offset[0] + c * offset[1]


def _reachable(nav_task: NavTask, start: tuple[float, float], goal: tuple[float, float],
               known_map: KnownMap | None = None, margin_m: float = PLANNER_CLEARANCE) -> tuple[float, float]:
    """Move an estimated goal that lies inside a known wall or obstacle to the nearest free spot around it.

    A monocular estimate can land behind a shelf face or in the shadow an obstacle casts in the first view; a
    planner asked to go there would give up and drive straight at it. The goal moves to the nearest free cell
    (round the obstacle, not back toward the start, which would stop the route in front of it), or, when no
    free cell lies within `GOAL_SHIFT_M`, to the last free point on the way. Free means free for the planner
    (the robot's radius plus the clearance `margin_m` it will keep), and only the obstacles it knows count
    (`known_map`; default: the true scene).
    """
    inflate = get_embodiment(nav_task.embodiment).radius + margin_m
    grid = known_map(inflate) if known_map is not None else build_grid(nav_task.scene(), inflate)
    s, g = np.asarray(start, float), np.asarray(goal, float)
    if grid.clearance_at(g) >= grid.inflate:
        return float(g[0]), float(g[1])
    gi, gj = grid.to_cell(g)
    r = int(math.ceil(GOAL_SHIFT_M / grid.resolution))
    ii, jj = np.mgrid[max(0, gi - r):gi + r + 1, max(0, gj - r):gj + r + 1]
    ii, jj = np.clip(ii, 0, grid.shape[0] - 1), np.clip(jj, 0, grid.shape[1] - 1)
    free = grid.clearance[ii, jj] >= grid.inflate
    if free.any():
        d = np.hypot(ii - gi, jj - gj)
        k = int(np.argmin(np.where(free, d, np.inf)))
        return tuple(float(v) for v in grid.to_world(int(ii.flat[k]), int(jj.flat[k])))
    for t in np.linspace(1.0, 0.0, 41):
        p = s + t * (g - s)
        if grid.clearance_at(p) >= grid.inflate:
            return float(p[0]), float(p[1])
    return float(s[0]), float(s[1])
