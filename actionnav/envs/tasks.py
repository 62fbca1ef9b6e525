"""Navigation task suites: instruction, start pose, goal region, generated from scene seeds.

Each task is drawn from its own scene seed; train / val / test use disjoint seed ranges, so the
evaluation rooms are never seen in training. Tasks are accepted on geometry alone (a collision-free
route with clearance exists and matches the category); whether the expert then solves them is
measured, not assumed.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np

from actionnav.envs.embodiments import DRONE, G1, WHEELED, Embodiment, get_embodiment
from actionnav.envs.planning import (
    OccupancyGrid,
    build_grid,
    cost_to_go,
    descend,
    path_length,
    plan_path,
    resample,
    shortcut,
    turn_angles,
)
from actionnav.envs.scenes import (
    Landmark,
    SceneSpec,
    generate_scene,
    scene_kind_for_seed,
)
from actionnav.geometry import wrap_angle
from actionnav.schema import FPS

STRAIGHT, OBSTACLE, PATH, TURNING = "straight_line", "obstacle_avoidance", "path_following", "turning"
FORWARD, ALTITUDE, BANKING = "forward", "altitude", "banking"

# Tasks per category for each embodiment's evaluation suite.
SUITES: dict[str, dict[str, int]] = {
    G1: {STRAIGHT: 15, OBSTACLE: 16, PATH: 10, TURNING: 9},
    WHEELED: {STRAIGHT: 4, OBSTACLE: 4, PATH: 2, TURNING: 2},
    DRONE: {FORWARD: 5, ALTITUDE: 4, BANKING: 4},
}
# `fresh`: a range kept for a study's final table, evaluated once, that no tuning or diagnosis has touched.
SPLITS = ("train", "val", "test", "fresh")
# Disjoint scene-seed ranges per split (and per embodiment inside a split).
_SPLIT_BASE = {"train": 0, "val": 1_000_000, "test": 2_000_000, "fresh": 3_000_000}
_EMB_OFFSET = {G1: 0, WHEELED: 200_000, DRONE: 400_000}
_VARIANT_OFFSET = 10_000  # training variants start after the train suite's seeds

PLANNER_CLEARANCE = 0.12  # m kept from obstacles beyond the robot radius
EPISODE_CAP = 200  # steps (20 s at 10 Hz): no task needs longer
GOAL_RADIUS = 0.5  # m, goal disc for reaching tasks (turning tasks: 0.35 m around the start)
_MAX_ROUTE = {G1: 9.0, WHEELED: 7.0, DRONE: 11.0}  # m, longest route per embodiment
_VERB = {G1: ["walk", "go", "head", "move"], WHEELED: ["drive", "go", "head", "roll"], DRONE: ["fly", "go", "head", "glide"]}


@dataclass(frozen=True)
class NavGoal:
    """Goal region: planar disc, plus heading (turning tasks) and altitude (drone) where required."""

    position: tuple[float, float]
    radius: float
    yaw: float | None = None
    yaw_tolerance: float = math.radians(15.0)
    altitude: float | None = None
    altitude_tolerance: float = 0.25


@dataclass(frozen=True)
class NavTask:
    """One navigation episode specification."""

    task_id: str
    category: str
    instruction: str
    embodiment: str
    scene_seed: int
    scene_kind: str
    start_pose: tuple[float, float, float, float]  # x, y, z (camera height), yaw
    goal: NavGoal
    max_steps: int
    split: str
    landmark: str | None = None  # name of the landmark the instruction refers to
    route_length: float = 0.0  # m, planner's route at task creation

    def scene(self) -> SceneSpec:
        return generate_scene(self.scene_kind, self.scene_seed)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NavTask:
        d = dict(d)
        d["goal"] = NavGoal(**{**d["goal"], "position": tuple(d["goal"]["position"])})
        d["start_pose"] = tuple(d["start_pose"])
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())


def suite_categories(embodiment: str) -> list[str]:
    return list(SUITES[embodiment])


def make_task_suite(embodiment: str, split: str = "train", category: str | None = None) -> list[NavTask]:
    """The evaluation suite of `embodiment` on `split` scene seeds (optionally one category)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return list(_task_suite(embodiment, split, None if category in (None, "all") else category))


@lru_cache(maxsize=32)
def _task_suite(embodiment: str, split: str, category: str | None) -> tuple[NavTask, ...]:
    """Planning every task takes seconds: a process makes each suite once (the tasks are frozen)."""
    layout = SUITES[embodiment] if category is None else {category: SUITES[embodiment][category]}
    base = _SPLIT_BASE[split] + _EMB_OFFSET[embodiment]
    tasks: list[NavTask] = []
    for c_idx, (cat, count) in enumerate(SUITES[embodiment].items()):
        if cat not in layout:
            continue
        tasks += _draw_tasks(embodiment, cat, count, base + c_idx * 1000, split, f"{embodiment}_{split}_{cat}")
    return tuple(tasks)


def apportion(layout: dict[str, int], count: int) -> dict[str, int]:
    """`count` split over the categories in `layout`'s proportions (largest remainder), so a sample of any
    size keeps the suite's category mix."""
    total = sum(layout.values())
    raw = {c: count * n / total for c, n in layout.items()}
    alloc = {c: int(math.floor(v)) for c, v in raw.items()}
    for c in sorted(raw, key=lambda c: raw[c] - alloc[c], reverse=True)[: count - sum(alloc.values())]:
        alloc[c] += 1
    return alloc


def make_task_variants(embodiment: str, count: int, split: str = "train", start: int = 0) -> list[NavTask]:
    """`count` extra tasks on fresh seeds of `split`, categories in the suite's proportions.

    Used by the dataset builder for many training episodes; `start` offsets the seed stream so
    several calls can draw disjoint variants.
    """
    alloc = apportion(SUITES[embodiment], count)
    base = _SPLIT_BASE[split] + _EMB_OFFSET[embodiment] + _VARIANT_OFFSET + start
    tasks: list[NavTask] = []
    for c_idx, (cat, n) in enumerate(alloc.items()):
        tasks += _draw_tasks(embodiment, cat, n, base + c_idx * 40_000, split, f"{embodiment}_{split}v{start}_{cat}")
    order = np.random.default_rng(start).permutation(len(tasks))  # interleave categories
    return [tasks[i] for i in order]


def _draw_tasks(embodiment: str, category: str, count: int, seed0: int, split: str, prefix: str) -> list[NavTask]:
    tasks: list[NavTask] = []
    seed = seed0
    while len(tasks) < count:
        task = generate_task(embodiment, category, seed, split, f"{prefix}_{len(tasks):03d}")
        seed += 1
        if task is not None:
            tasks.append(task)
        if seed - seed0 > 50 * count + 100:
            raise RuntimeError(f"could not draw {count} {category} tasks for {embodiment}")
    return tasks


# ----------------------------------------------------------------------------------------------------
# Generation


@dataclass
class _Ctx:
    scene: SceneSpec
    emb: Embodiment
    grid: OccupancyGrid
    rng: np.random.Generator
    seed: int

    @property
    def verb(self) -> str:
        return str(self.rng.choice(_VERB[self.emb.name]))


def generate_task(embodiment: str, category: str, scene_seed: int, split: str, task_id: str) -> NavTask | None:
    """One task of `category` in the scene of `scene_seed`, or None when this scene cannot host it."""
    emb = get_embodiment(embodiment)
    kind = scene_kind_for_seed(scene_seed)
    scene = generate_scene(kind, scene_seed)
    grid = build_grid(scene, emb.radius + PLANNER_CLEARANCE)
    cat_idx = list(SUITES[embodiment]).index(category)
    ctx = _Ctx(scene, emb, grid, np.random.default_rng([scene_seed, cat_idx, 7]), scene_seed)
    maker = {
        STRAIGHT: _straight, OBSTACLE: _obstacle, PATH: _path_following, TURNING: _turning,
        FORWARD: _drone_forward, ALTITUDE: _drone_altitude, BANKING: _path_following,
    }[category]
    for _ in range(40):
        spec = maker(ctx)
        if spec is None:
            continue
        start, goal, instruction, landmark, route = spec
        return NavTask(
            task_id=task_id, category=category, instruction=instruction, embodiment=embodiment,
            scene_seed=scene_seed, scene_kind=kind, start_pose=tuple(float(v) for v in start), goal=goal,
            max_steps=_max_steps(emb, route, start, goal), split=split, landmark=landmark, route_length=route,
        )
    return None


def _max_steps(emb: Embodiment, route: float, start: tuple[float, ...], goal: NavGoal) -> int:
    """Twice the time a careful robot needs (cruise at half the limit), plus slack, capped."""
    turn = abs(wrap_angle(goal.yaw - start[3])) if goal.yaw is not None else 1.0
    climb = abs(goal.altitude - start[2]) / emb.vy_max if goal.altitude is not None else 0.0
    seconds = route / (0.5 * emb.vx_max) + turn / (0.5 * emb.omega_max) + climb + 3.0
    return int(min(EPISODE_CAP, math.ceil(1.5 * seconds * FPS) + 20))


def _bearing(a: np.ndarray, b: np.ndarray) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


def _random_free(ctx: _Ctx, extra_clearance: float = 0.2) -> np.ndarray | None:
    ok = ctx.grid.clearance > ctx.grid.inflate + extra_clearance
    ii, jj = np.nonzero(ok)
    if len(ii) == 0:
        return None
    k = int(ctx.rng.integers(len(ii)))
    return ctx.grid.to_world(int(ii[k]), int(jj[k]))


def _approach(ctx: _Ctx, lm: Landmark) -> np.ndarray | None:
    """A comfortable free point next to the landmark, where 'at the landmark' ends."""
    p = np.asarray(lm.position, dtype=np.float64)
    ok = ctx.grid.clearance > ctx.grid.inflate + 0.15
    ii, jj = np.nonzero(ok)
    pts = np.stack([ctx.grid.origin[0] + jj * ctx.grid.resolution, ctx.grid.origin[1] + ii * ctx.grid.resolution], axis=1)
    d = np.linalg.norm(pts - p[None], axis=1)
    k = int(np.argmin(d))
    return pts[k] if d[k] < 2.0 else None


def _phrase(ctx: _Ctx, lm: Landmark, start: np.ndarray) -> str | None:
    """How to refer to `lm` unambiguously from `start` (None if it cannot be)."""
    same = [o for o in ctx.scene.landmarks if o.phrase == lm.phrase]
    if len(same) == 1:
        return lm.phrase
    nearest = min(same, key=lambda o: math.dist(o.position, start))
    if nearest.name == lm.name:
        return lm.phrase.replace("the ", "the nearest ", 1)
    return None


def _goal_landmarks(ctx: _Ctx) -> list[Landmark]:
    kinds = ("table", "shelf", "door", "chair", "corridor_end", "marker", "pallet", "cart", "bed", "box")
    return [lm for lm in ctx.scene.landmarks if lm.kind in kinds]


def _pick(ctx: _Ctx, items: list[Any]) -> Any:
    return items[int(ctx.rng.integers(len(items)))]


def _start_z(ctx: _Ctx) -> float:
    if ctx.emb.vy_mode == "climb":
        return float(np.round(ctx.rng.uniform(1.0, 1.8), 1))
    return ctx.emb.camera_height


def _straight(ctx: _Ctx, altitude: bool = False):
    lm = _pick(ctx, _goal_landmarks(ctx))
    g = _approach(ctx, lm)
    s = _random_free(ctx)
    if g is None or s is None:
        return None
    dist = float(np.linalg.norm(g - s))
    if not 2.5 <= dist <= min(7.0, _MAX_ROUTE[ctx.emb.name]) or not ctx.grid.segment_free(s, g, ctx.grid.inflate + 0.08):
        return None
    name = _phrase(ctx, lm, s)
    if name is None:
        return None
    yaw = _bearing(s, g) + math.radians(float(ctx.rng.uniform(-8, 8)))
    z = _start_z(ctx)
    v = ctx.verb
    text = str(_pick(ctx, [
        f"{v} toward {name}", f"{v} straight to {name} and stop", f"{v} forward to {name}",
        f"{v} straight ahead until you reach {name}", f"go to {name} in a straight line and stop there",
        f"{v} directly to {name}",
    ]))
    goal = NavGoal((float(g[0]), float(g[1])), GOAL_RADIUS)
    return (s[0], s[1], z, yaw), goal, _cap(text), lm.name, dist


def _obstacle(ctx: _Ctx):
    small = [b for b in ctx.scene.solid_boxes if b.small]
    if not small:
        return None
    ob = _pick(ctx, small)
    kind_phrase = {"pallet": "the pallet", "box": "the stack of boxes", "chair": "the chair", "cart": "the cart",
                   "bed": "the bed", "table": "the table"}.get(ob.kind, "the obstacle")
    c = np.array(ob.center[:2])
    ang = float(_pick(ctx, [0.0, math.pi, 0.5 * math.pi, -0.5 * math.pi])) + float(ctx.rng.uniform(-0.3, 0.3))
    d = np.array([math.cos(ang), math.sin(ang)])
    perp = np.array([-d[1], d[0]])
    half = abs(ob.half[0] * d[0]) + abs(ob.half[1] * d[1])
    s = c - d * (half + float(ctx.rng.uniform(1.3, 2.6))) + perp * float(ctx.rng.uniform(-0.2, 0.2))
    past = float(ctx.rng.uniform(1.3, 2.6))  # the goal this far past the far face, stated to the half metre
    g = c + d * (half + past) + perp * float(ctx.rng.uniform(-0.2, 0.2))
    need = ctx.grid.inflate + 0.12
    if ctx.grid.clearance_at(s) < need or ctx.grid.clearance_at(g) < need:
        return None
    if ctx.grid.segment_free(s, g, 0.0):  # the straight line must actually hit something
        return None
    # ... and what it hits first must be this obstacle.
    path = plan_path(ctx.grid, s, g)
    if path is None:
        return None
    route = path_length(path)
    euclid = float(np.linalg.norm(g - s))
    if route > 1.7 * euclid or route > _MAX_ROUTE[ctx.emb.name]:
        return None
    deviation = float(np.max(np.abs((path - s[None]) @ perp)))
    if deviation < 0.3:
        return None
    name = kind_phrase
    near = [lm for lm in ctx.scene.landmarks if lm.kind == "marker" and math.dist(lm.position, g) < 1.2]
    v = ctx.verb
    said = f"about {round(2.0 * past) / 2.0:g} m beyond it"
    tail = f"to {near[0].phrase}" if near else f"and stop {said}"
    side = "left" if (path[len(path) // 2] - s) @ perp > 0 else "right"
    text = str(_pick(ctx, [
        f"{v} around {name} {tail}", f"{v} past {name} {tail}", f"go around {name} on the {side} {tail}",
        f"avoid {name} and {v} on {tail if near else said + ', then stop'}",
        f"{v} forward, steer {side} around {name} {tail}",
    ]))
    yaw = _bearing(s, g) + math.radians(float(ctx.rng.uniform(-5, 5)))
    goal = NavGoal((float(g[0]), float(g[1])), GOAL_RADIUS)
    return (s[0], s[1], _start_z(ctx), yaw), goal, _cap(text), ob.name, route


def _path_following(ctx: _Ctx):
    lm = _pick(ctx, _goal_landmarks(ctx))
    g = _approach(ctx, lm)
    if g is None:
        return None
    field = cost_to_go(ctx.grid, g)  # one field, many candidate starts
    for _ in range(12):
        s = _random_free(ctx)
        if s is None or float(np.linalg.norm(g - s)) < 3.0 or ctx.grid.segment_free(s, g, ctx.grid.inflate + 0.1):
            continue
        raw = descend(ctx.grid, field, s)
        if raw is None:
            continue
        path = resample(shortcut(ctx.grid, np.concatenate([s[None], raw, g[None]])))
        route = path_length(path)
        if not 4.0 <= route <= _MAX_ROUTE[ctx.emb.name]:
            continue
        turns = turn_angles(path, min_turn_deg=45.0)
        if 1 <= len(turns) <= 2 and _phrase(ctx, lm, s) is not None:
            break
    else:
        return None
    name = _phrase(ctx, lm, s)
    if name is None:
        return None
    dirs = ["left" if t > 0 else "right" for t in turns]
    # A landmark near the first corner gives "move past the X and turn right".
    corner = _first_corner(path)
    passing = [o for o in ctx.scene.landmarks if o.kind in ("shelf", "door", "chair", "pallet", "table", "cart", "bed")
               and o.name != lm.name and math.dist(o.position, corner) < 2.2 and _phrase(ctx, o, s) is not None]
    v = ctx.verb
    turn_words = " and then ".join(f"turn {d}" for d in dirs)
    bank = "bank" if ctx.emb.vy_mode == "climb" else "turn"
    options = [f"{v} ahead, {turn_words}, and stop at {name}", f"follow the path to {name}: {turn_words} on the way",
               f"{v} to {name}; you will need to {turn_words}"]
    if passing:
        p_name = _phrase(ctx, passing[0], s)
        options += [f"{v} past {p_name} and {bank} {dirs[0]}, then stop at {name}",
                    f"move past {p_name}, {bank} {dirs[0]} and {v} to {name}"]
    if ctx.emb.vy_mode == "climb":
        options += [f"bank {dirs[0]} around the corner and fly to {name}"]
    yaw = _bearing(s, path[min(len(path) - 1, 20)]) + math.radians(float(ctx.rng.uniform(-8, 8)))
    z = _start_z(ctx)
    goal = NavGoal((float(g[0]), float(g[1])), GOAL_RADIUS,
                   altitude=z if ctx.emb.vy_mode == "climb" else None, altitude_tolerance=0.3)
    return (s[0], s[1], z, yaw), goal, _cap(str(_pick(ctx, options))), lm.name, route


def _first_corner(path: np.ndarray) -> np.ndarray:
    """Point of the largest heading change over the first half of the path."""
    if len(path) < 5:
        return path[-1]
    h = np.unwrap(np.arctan2(np.diff(path[:, 1]), np.diff(path[:, 0])))
    k = 10
    if len(h) <= 2 * k:
        return path[len(path) // 2]
    change = np.abs(h[2 * k:] - h[:-2 * k])
    return path[int(np.argmax(change)) + k]


def _turning(ctx: _Ctx):
    s = _random_free(ctx, extra_clearance=0.3)
    if s is None:
        return None
    cands = [lm for lm in _goal_landmarks(ctx) if 1.5 < math.dist(lm.position, s) < 9.0]
    if not cands:
        return None
    lm = _pick(ctx, cands)
    name = _phrase(ctx, lm, s)
    if name is None:
        return None
    target = _bearing(s, np.asarray(lm.position))
    delta = float(ctx.rng.uniform(math.radians(60), math.radians(180))) * float(_pick(ctx, [-1.0, 1.0]))
    start_yaw = wrap_angle(target - delta)
    side = "left" if delta > 0 else "right"
    if abs(delta) > math.radians(150):
        options = [f"turn around to face {name}", f"turn around until {name} is in front of you", f"face {name} behind you"]
    else:
        options = [f"turn {side} to face {name}", f"rotate {side} until you face {name}", f"turn {side} toward {name} and hold still",
                   f"stay in place and turn {side} to look at {name}"]
    goal = NavGoal((float(s[0]), float(s[1])), 0.35, yaw=float(target), yaw_tolerance=math.radians(15.0))
    return (s[0], s[1], _start_z(ctx), start_yaw), goal, _cap(str(_pick(ctx, options))), lm.name, 0.0


def _drone_forward(ctx: _Ctx):
    spec = _straight(ctx)
    if spec is None:
        return None
    start, goal, _, lm_name, route = spec
    name = _phrase(ctx, ctx.scene.landmark(lm_name), np.array(start[:2]))
    text = str(_pick(ctx, [f"fly straight toward {name} at constant height", f"fly forward to {name} and hover",
                           f"keep your altitude and fly to {name}", f"glide straight ahead to {name} and hold position"]))
    goal = replace(goal, altitude=start[2], altitude_tolerance=0.3)
    return start, goal, _cap(text), lm_name, route


def _drone_altitude(ctx: _Ctx):
    emb = ctx.emb
    if ctx.rng.random() < 0.4:  # climb or descend in place
        s = _random_free(ctx, extra_clearance=0.3)
        if s is None:
            return None
        z0 = float(np.round(ctx.rng.uniform(emb.z_min + 0.2, emb.z_max - 0.2), 1))
        z1 = float(np.round(ctx.rng.uniform(emb.z_min + 0.2, emb.z_max - 0.2), 1))
        if abs(z1 - z0) < 0.6:
            return None
        word = "climb" if z1 > z0 else "descend"
        text = str(_pick(ctx, [f"{word} to {z1:.1f} metres and hover", f"{word} in place to a height of {z1:.1f} m",
                               f"hold position and {word} to {z1:.1f} metres"]))
        goal = NavGoal((float(s[0]), float(s[1])), 0.4, altitude=z1, altitude_tolerance=0.2)
        return (s[0], s[1], z0, float(ctx.rng.uniform(-math.pi, math.pi))), goal, _cap(text), None, 0.0
    spec = _straight(ctx)
    if spec is None:
        return None
    start, goal, _, lm_name, route = spec
    z1 = float(np.round(ctx.rng.uniform(emb.z_min + 0.2, emb.z_max - 0.2), 1))
    if abs(z1 - start[2]) < 0.6:
        return None
    name = _phrase(ctx, ctx.scene.landmark(lm_name), np.array(start[:2]))
    word = "climb" if z1 > start[2] else "descend"
    text = str(_pick(ctx, [f"{word} to {z1:.1f} metres while flying toward {name}", f"fly to {name} and {word} to {z1:.1f} m on the way",
                           f"{word} to about {z1:.1f} metres and stop at {name}"]))
    goal = replace(goal, altitude=z1, altitude_tolerance=0.2)
    return start, goal, _cap(text), lm_name, route


def _cap(text: str) -> str:
    return text[0].upper() + text[1:] + ("" if text.endswith(".") else ".")
