"""The route's goal from I_0 and its depth: find the instance the words name, then where to stop at it.

A robot's head camera gives depth with its first image, so the landmark's position comes from the depth of
its own pixels, not from where its blob meets the floor. Which instance: paint, kind by shape (a marker is
on the floor, a door a tall frame, a shelf a row of uprights), the ordinal ("first", "second", "nearest"),
the side the instructed turns go to and, for a straight route, what lies ahead. Unpainted landmarks are
what depth shows on the way (the first thing ahead; an aisle's end past its rack faces; a corridor's
far wall). None means the depth did not settle it and the caller falls back to the pixels-only rules.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from actionnav.envs.embodiments import get_embodiment
from stage1_agent.intent import Intent
from stage1_agent.perception import Camera, lift
from stage1_agent.perception.aim import BEYOND_M, RESOLUTION_M, ViewMap, beyond, corridor_end
from stage1_agent.perception.instances import RACK_SPACING_M, Instance, find_instances, low_objects
from stage1_agent.records import MotionPlan, Task
from stage1_agent.targets import OBSTACLES, Target, named_turns, on_route_side, route_side

STRAIGHT_BEARING_DEG = 15.0  # a straight route's landmark lies about this close to straight ahead
FACE_MIN_DEG = 30.0  # a turn-in-place target seen at least this far round is faced directly (nearer the middle of
# I_0 it is not what "turn toward" means: the loop explores instead)
# The kinds by shape that can be the instance each painted noun names.
SHAPES = {"marker": ("marker",), "door": ("door", "object"), "shelf": ("shelf", "object")}
MIN_TOP_M = {"door": 1.6, "shelf": 1.6}  # a door or rack seen only in part still stands this tall
STRAIGHT_GOAL_DEG = 9.0  # ... and the spot it stops at, closer still ...
AHEAD_WEIGHT = 0.3  # ... the nearer the line ahead the better (per metre off it)
COMFORT_M = {"door": 0.12}  # a doorway is walked into: less room kept than beside a rack or a chair
LINTEL_SEEN_M = 1.0  # a lintel footprint this long is most of a doorway's (1.36 m): it places the door
SOLID_KINDS = ("shelf", "object")  # instances whose every seen point stands on the floor beneath it ...
WALKED_ONTO = ("marker", "door")  # ... unless the words name what a route walks onto or into
FURNITURE_BEARING_DEG = 25.0  # a straight route's unpainted landmark: the nearest furniture about this close ahead


def _fits(inst: Instance, target: Target) -> bool:
    """Whether an instance's shape can be what the words name."""
    noun = target.kind or target.noun or ""
    return inst.kind in SHAPES.get(noun, ("marker", "door", "shelf", "object")) and inst.top_m >= MIN_TOP_M.get(noun, 0.0)


def _pick(found: list[Instance], target: Target, straight: bool, side: int) -> Instance | None:
    """The instance the words name among those of its paint, or None."""
    ok = [i for i in found if _fits(i, target) and on_route_side(i.bearing_deg, side)]
    if straight:
        ahead = [i for i in ok if abs(i.bearing_deg) <= STRAIGHT_BEARING_DEG]
        ok = ahead or ok
    if not ok:
        return None
    if target.ordinal is not None:
        return sorted(ok, key=lambda i: i.near_m)[min(target.ordinal, len(ok) - 1)]
    return max(ok, key=lambda i: i.pixels)


def rack_body(inst: Instance, found: list[Instance]) -> np.ndarray:
    """(N, 2) floor a solid landmark stands on, for the stop to keep clear of: its own points at every height
    (a rack's uprights stand on the floor even where a pallet hides their feet) and, for a rack, the whole
    footprint they span with the other uprights of its paint within RACK_SPACING_M (decks and goods stand
    between them where depth saw only the floor under a deck): the points' convex hull, filled."""
    pts = [np.asarray(inst.footprint, dtype=np.float64).reshape(-1, 2)]
    for other in found:
        gap = float(np.linalg.norm(np.asarray(other.centre) - np.asarray(inst.centre)))
        if other is not inst and other.kind in SOLID_KINDS and other.top_m >= MIN_TOP_M["shelf"] and gap <= RACK_SPACING_M:
            pts.append(np.asarray(other.footprint, dtype=np.float64).reshape(-1, 2))
    body = np.concatenate(pts)
    if not found or len(body) < 3:
        return body
    lo = body.min(axis=0)
    cells = np.round((body - lo) / RESOLUTION_M).astype(np.int32)
    raster = np.zeros(tuple(cells.max(axis=0)[::-1] + 1), np.uint8)
    cv2.fillConvexPoly(raster, cv2.convexHull(cells.reshape(-1, 1, 2)), 1)
    i, j = np.nonzero(raster)
    return np.concatenate([body, lo + RESOLUTION_M * np.stack([j, i], axis=1)])


def _plan(plan: MotionPlan, target: Target, goal: np.ndarray, how: str, method: str) -> MotionPlan:
    fwd, left = float(goal[0]), float(goal[1])
    return plan.with_(goal_forward_m=round(fwd, 3), goal_left_m=round(left, 3), distance_m=round(math.hypot(fwd, left), 3),
                      target=target.label or (target.noun or "").replace("_", " "), grounding=how,
                      grounding_method=method)


def _past_obstacle(view: ViewMap, target: Target, image: np.ndarray, points: np.ndarray,
                   ) -> tuple[np.ndarray, str, str, np.ndarray] | None:
    """The goal of a route around an obstacle: past its far face by the usual stretch, or at the marker
    named after it, taken onto the way past the obstacle; with the obstacle's middle (start frame)."""
    kind = target.kind if target.beyond else target.passing
    seen = beyond(view, kind or "")
    if seen is None:
        return None
    near, depth = seen
    ahead = np.array([1.0, 0.0])  # the route runs past the obstacle in the start heading's direction
    lo, hi = near + depth + BEYOND_M[0], near + depth + BEYOND_M[1]
    marks = [i for i in find_instances(image, points, target.look) if i.kind == "marker"] if target.look and not target.beyond else []
    middle = ahead * (near + 0.5 * depth)
    if marks:
        m = np.asarray(min(marks, key=lambda i: abs(i.bearing_deg)).centre)
        rng = float(np.clip(m @ ahead, lo, hi))
        return ahead * rng, f"{target.label} at {m[0]:.1f}, {m[1]:+.1f} m, beyond the {kind} {near:.2f} m ahead", "depth_around:marker", middle
    rng = near + depth + target.aim_past_m
    return ahead * rng, f"{kind} {near:.2f} m ahead, {depth:.1f} m deep; goal {rng - near - depth:.1f} m past it", f"depth_beyond:{kind}", middle


def ground_in_depth(plan: MotionPlan, intent: Intent, task: Task, target: Target, image: np.ndarray,
                    depth: np.ndarray, camera: Camera) -> MotionPlan | None:
    """The plan's goal from I_0's depth, or None when depth does not locate what the words name."""
    points = lift(depth, camera)
    radius = get_embodiment(task.embodiment).radius
    emb = get_embodiment(task.embodiment)
    view = ViewMap.seen_by(points, camera.height_m, emb.body_height)
    turns = named_turns(task.instruction)
    side = route_side(task.instruction) if intent.moves else 0
    straight = intent.moves and not turns and not intent.avoid
    if not intent.moves:  # depth settles a turn only by a target in view; else the words' turn, to explore from
        return _face(plan, intent, target, image, points) or plan.with_(
            goal_forward_m=0.0, goal_left_m=0.0, target=target.label, grounding="turn from instruction (target not in I_0)",
            grounding_method=f"turn_instruction:{abs(float(plan.turn_deg)):.0f}")
    if intent.avoid and (target.beyond or target.passing):
        found = _past_obstacle(view, target, image, points)
        if found is not None:
            goal, how, method, middle = found
            planned = _plan(plan, target, goal, how, method)
            side = intent.pass_side
            if not side:
                return planned
            return planned.with_(pass_side=side, passing_m=(round(float(middle[0]), 3), round(float(middle[1]), 3)),
                                 grounding=f"{planned.grounding}; passing it on the {'left' if side > 0 else 'right'}")
    noun = target.kind or target.noun
    centre = how = None
    if noun in OBSTACLES and straight:  # furniture: what depth shows standing free, whatever its material
        ahead = [(mid, near) for mid, near in low_objects(points)
                 if abs(math.degrees(math.atan2(mid[1], mid[0]))) <= FURNITURE_BEARING_DEG]
        if ahead:
            centre, near = ahead[0]
            how = f"{noun} taken as the nearest furniture ahead, {near:.2f} m"
    elif target.look:
        found = find_instances(image, points, target.look)
        inst = _pick(found, target, straight, side)
        if inst is not None:
            # A door is where its lintel is, when most of the lintel shows (a sliver of it seen past a jamb is not)
            lintel = noun == "door" and inst.upper is not None and inst.upper_span_m >= LINTEL_SEEN_M
            centre = np.asarray(inst.upper if lintel else inst.centre)
            how = f"{target.label} ({inst.kind}, {inst.parts} part(s)) at {inst.centre[0]:.2f}, {inst.centre[1]:+.2f} m"
            if inst.kind in SOLID_KINDS and noun not in WALKED_ONTO:
                view = view.with_obstacles(rack_body(inst, found if noun == "shelf" else []))
    elif noun == "corridor_end" and straight:
        centre, how = corridor_end(view, radius, aisle="aisle" in task.instruction.lower())
    if centre is None:
        return None
    goal = view.stop_near(centre, radius, STRAIGHT_GOAL_DEG if straight else 180.0, COMFORT_M.get(noun or "", None),
                          ahead_weight=AHEAD_WEIGHT if straight else 0.0)
    if goal is None:
        return None
    return _plan(plan, target, goal, f"{how}; stop at {goal[0]:.2f}, {goal[1]:+.2f} m", f"depth:{noun or 'landmark'}")


def way_off(task: Task, depth: np.ndarray, camera: Camera, side: float) -> tuple[float, float] | None:
    """(how far ahead, how far to the side the wall stands) of the first way off to `side` along the way
    ahead that I_0's depth shows (`ViewMap.opening`): where "go ahead, then turn left" turns. None if none."""
    emb = get_embodiment(task.embodiment)
    view = ViewMap.seen_by(lift(depth, camera), camera.height_m, emb.body_height)
    return view.opening(side, view.hit(0.0, emb.radius + 0.1))


def _face(plan: MotionPlan, intent: Intent, target: Target, image: np.ndarray, points: np.ndarray) -> MotionPlan | None:
    """A turn in place toward a landmark already in view: face it (else the caller's instructed turn)."""
    if not target.look or not intent.turn_sign:
        return None
    seen = [i for i in find_instances(image, points, target.look)
            if _fits(i, target) and np.sign(i.bearing_deg) == intent.turn_sign and abs(i.bearing_deg) > FACE_MIN_DEG]
    if not seen:
        return None
    inst = max(seen, key=lambda i: i.pixels)
    return plan.with_(goal_forward_m=0.0, goal_left_m=0.0, turn_deg=round(inst.bearing_deg, 1), target=target.label,
                      grounding=f"{target.label} seen at {inst.bearing_deg:+.0f} deg", grounding_method=f"turn_seen:{target.kind}")
