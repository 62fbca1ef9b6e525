"""Route geometry from what Stage I actually knows: the instruction and the first image I_0.

The prompt's motion plan carries the goal as an offset in the robot's start frame (metres forward,
metres left) plus the turn, estimated by looking for the instruction's landmark in I_0
(`perception.sight`). Nothing here reads the task's true goal: when the landmark is not in view, or
is not one a colour can find, the plan falls back to nominal guesses (a few metres ahead; a 90 degree
turn the way the instruction says). Those guesses are what make first attempts fail in the paper's
ways (scale mismatch, wrong or partial turns), and what the judge and refinements then correct.
"""

from __future__ import annotations

import math

import numpy as np

from stage1_agent.depth_grounding import ground_in_depth, way_off
from stage1_agent.intent import Intent
from stage1_agent.perception import camera_for, sight
from stage1_agent.records import MotionPlan, Task
from stage1_agent.perception.aim import obstacle_depth
from stage1_agent.targets import instruction_target, named_turns, on_route_side, resolve_target, route_side
from stage1_agent.tasks import first_depth, first_image

NOMINAL_RANGE_M = 4.0  # goal distance assumed when the landmark cannot be located in I_0
PATH_GUESS_M = (3.0, 2.5)  # forward, sideways guess for a route whose goal is round a corner
PATH_GUESS_U_M = (1.5, 4.5)  # ... round two corners the same way (a U: back alongside the way in)
THROUGH_M = 1.8  # a goal round the corner of a way off that I_0's depth shows: this far past the wall's line


def _offset(range_m: float, bearing_deg: float) -> tuple[float, float]:
    b = math.radians(bearing_deg)
    return range_m * math.cos(b), range_m * math.sin(b)


def start_height(task: Task) -> float | None:
    """The robot's own start altitude (drones fly at the task's start height; known to the robot)."""
    sim = task.sim_task
    return float(sim.start_pose[2]) if sim is not None and task.embodiment == "drone" else None


def ground_missing_goal(plan: MotionPlan, task: Task) -> MotionPlan:
    """A VLM's plan that names no goal offset gets the one this module reads from I_0 (and says so), so that
    no generator has to guess where the route ends. The VLM's own turn, distance and wording are kept."""
    if plan.goal_forward_m is not None and plan.goal_left_m is not None:
        return plan
    from stage1_agent.intent import parse_instruction

    grounded = ground_plan(plan, parse_instruction(task.instruction), task, first_image(task), first_depth(task))
    return plan.with_(goal_forward_m=grounded.goal_forward_m, goal_left_m=grounded.goal_left_m,
                      target=plan.target or grounded.target, grounding_method=grounded.grounding_method,
                      grounding=f"goal from I_0 by the offline grounding (the VLM gave none): {grounded.grounding}")


def ground_plan(plan: MotionPlan, intent: Intent, task: Task, image: np.ndarray | None,
                depth: np.ndarray | None = None) -> MotionPlan:
    """Fill the plan's goal offset, turn and target from the instruction and I_0 (with its depth, when the
    robot has a depth camera: `depth_grounding`; else flat-ground sightings from the pixels alone)."""
    camera = camera_for(task.embodiment, start_height(task))
    target = resolve_target(instruction_target(task.instruction), image, camera)
    if image is not None and depth is not None:
        found = ground_in_depth(plan, intent, task, target, image, depth, camera)
        if found is not None:
            return found
    seen = sight(image, target.look, camera, kind=target.kind) if (image is not None and target.look) else None
    notes: list[str] = []
    via: tuple[float, float] | None = None
    moves = intent.moves
    side = route_side(task.instruction) if moves else 0
    if seen is not None and not on_route_side(seen.bearing_deg, side):
        notes.append(f"{target.label} seen at {seen.bearing_deg:+.0f} deg, against the instructed turns: another one")
        seen = None
    if not moves:
        turn = plan.turn_deg
        method = f"turn_instruction:{abs(float(turn)):.0f}"  # asked 90 and asked 180 err differently: never pooled
        if seen is not None and intent.turn_sign and np.sign(seen.bearing_deg) == intent.turn_sign and abs(seen.bearing_deg) > 15:
            turn = seen.bearing_deg  # the landmark is already in view: face it
            notes.append(f"{target.label} seen at {seen.bearing_deg:+.0f} deg")
            method = f"turn_seen:{target.kind or 'landmark'}"
        return plan.with_(goal_forward_m=0.0, goal_left_m=0.0, turn_deg=float(turn), target=target.label,
                          grounding="; ".join(notes) or "turn from instruction", grounding_method=method)
    if seen is not None and seen.range_m is not None and target.beyond:
        # Past the obstacle: its near face, its depth, then the stretch beyond it, on the same bearing.
        past = target.aim_past_m
        rng = seen.range_m + obstacle_depth(target.kind or "") + past
        fwd, left = _offset(rng, seen.bearing_deg)
        how = f"{target.label} seen at {seen.bearing_deg:+.0f} deg, {seen.range_m:.2f} m; goal {past:.1f} m past it"
        method = f"beyond:{target.kind}"
    elif seen is not None and seen.range_m is not None:
        rng = max(0.8, seen.range_m - target.standoff_m)
        fwd, left = _offset(rng, seen.bearing_deg)
        how = f"{target.label} seen at {seen.bearing_deg:+.0f} deg, floor range {seen.range_m:.2f} m"
        method = f"range:{target.kind or 'landmark'}"
    elif seen is not None:
        fwd, left = _offset(NOMINAL_RANGE_M, seen.bearing_deg)
        how = f"{target.label} seen at {seen.bearing_deg:+.0f} deg, range unknown (nominal)"
        method = f"bearing:{target.kind or 'landmark'}"
    elif intent.turn_sign and (intent.follow_path or intent.forward):
        double = side != 0 and len(named_turns(task.instruction)) >= 2
        fwd, sideways = PATH_GUESS_U_M if double else PATH_GUESS_M
        left = (side or intent.turn_sign) * sideways
        how = "goal round two corners the same way: U-turn guess" if double else "goal round the corner: nominal forward + turn-side guess"
        method = "u_turn_guess" if double else "corner_guess"
        corner = way_off(task, depth, camera, float(side or intent.turn_sign)) if depth is not None else None
        if corner is not None:  # turn where I_0 shows the way off: pass in front of it, then go through
            ahead, wall = corner
            via = (round(ahead, 2), 0.0)
            if not double:
                fwd, left = ahead, (side or intent.turn_sign) * (wall + THROUGH_M)
            how = f"{how}, turning at the way off {ahead:.1f} m ahead (wall {wall:.1f} m to the side)"
            method = f"{method}:opening"
    else:
        fwd, left = NOMINAL_RANGE_M * (1.0 if intent.forward >= 0 else -1.0), 0.0
        how = "target not located in I_0: nominal range ahead"
        method = "nominal"
    length = math.hypot(fwd, left) if via is None else math.hypot(*via) + math.hypot(fwd - via[0], left - via[1])
    return plan.with_(goal_forward_m=round(fwd, 3), goal_left_m=round(left, 3), distance_m=round(length, 3),
                      target=target.label, grounding="; ".join([*notes, how]), grounding_method=method, via_m=via)
