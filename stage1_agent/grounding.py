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
import re
from dataclasses import dataclass

import numpy as np

from stage1_agent.intent import Intent
from stage1_agent.perception import PAINT, camera_for, sight
from stage1_agent.records import MotionPlan, Task

NOMINAL_RANGE_M = 4.0  # goal distance assumed when the landmark cannot be located in I_0
PATH_GUESS_M = (3.0, 2.5)  # forward, sideways guess for a route whose goal is round a corner
# Where the robot should stop relative to the landmark's visible floor contact: beyond the near edge
# of a floor pad (its centre), short of a solid face (doors, shelves) by a comfortable standoff.
STANDOFF_M = {"marker": -0.3, "door": 0.45, "shelf": 0.45}
_KINDS = ("marker", "door", "shelf")


@dataclass(frozen=True)
class Target:
    """The landmark the instruction ends at, as far as words alone say (colour + kind)."""

    colour: str | None
    kind: str | None

    @property
    def label(self) -> str:
        return " ".join(w for w in (self.colour, self.kind) if w)


def instruction_target(instruction: str) -> Target:
    """The last coloured landmark named (instructions end at their goal: "... then stop at the X")."""
    words = re.findall(r"[a-z]+", instruction.lower())
    for i in range(len(words) - 1, -1, -1):
        if words[i] in PAINT:
            kind = next((w for w in words[i + 1:i + 4] if w in _KINDS), None)
            return Target(words[i], kind)
    return Target(None, None)


def _offset(range_m: float, bearing_deg: float) -> tuple[float, float]:
    b = math.radians(bearing_deg)
    return range_m * math.cos(b), range_m * math.sin(b)


def start_height(task: Task) -> float | None:
    """The robot's own start altitude (drones fly at the task's start height; known to the robot)."""
    sim = task.sim_task
    return float(sim.start_pose[2]) if sim is not None and task.embodiment == "drone" else None


def ground_plan(plan: MotionPlan, intent: Intent, task: Task, image: np.ndarray | None) -> MotionPlan:
    """Fill the plan's goal offset, turn and target from the instruction and I_0."""
    target = instruction_target(task.instruction)
    seen = sight(image, target.colour, camera_for(task.embodiment, start_height(task))) if (
        image is not None and target.colour) else None
    notes: list[str] = []
    moves = bool(intent.forward or intent.lateral or intent.avoid or intent.follow_path)
    if not moves:
        turn = plan.turn_deg
        method = "turn_instruction"
        if seen is not None and intent.turn_sign and np.sign(seen.bearing_deg) == intent.turn_sign and abs(seen.bearing_deg) > 15:
            turn = seen.bearing_deg  # the landmark is already in view: face it
            notes.append(f"{target.label} seen at {seen.bearing_deg:+.0f} deg")
            method = f"turn_seen:{target.kind or 'landmark'}"
        return plan.with_(goal_forward_m=0.0, goal_left_m=0.0, turn_deg=float(turn), target=target.label,
                          grounding="; ".join(notes) or "turn from instruction", grounding_method=method)
    if seen is not None and seen.range_m is not None:
        rng = max(0.8, seen.range_m - STANDOFF_M.get(target.kind or "", 0.3))
        fwd, left = _offset(rng, seen.bearing_deg)
        how = f"{target.label} seen at {seen.bearing_deg:+.0f} deg, floor range {seen.range_m:.2f} m"
        method = f"range:{target.kind or 'landmark'}"
    elif seen is not None:
        fwd, left = _offset(NOMINAL_RANGE_M, seen.bearing_deg)
        how = f"{target.label} seen at {seen.bearing_deg:+.0f} deg, range unknown (nominal)"
        method = f"bearing:{target.kind or 'landmark'}"
    elif intent.turn_sign and (intent.follow_path or intent.forward):
        fwd, left = PATH_GUESS_M[0], intent.turn_sign * PATH_GUESS_M[1]
        how = "goal round the corner: nominal forward + turn-side guess"
        method = "corner_guess"
    else:
        fwd, left = NOMINAL_RANGE_M * (1.0 if intent.forward >= 0 else -1.0), 0.0
        how = "target not located in I_0: nominal range ahead"
        method = "nominal"
    return plan.with_(goal_forward_m=round(fwd, 3), goal_left_m=round(left, 3), distance_m=round(math.hypot(fwd, left), 3),
                      target=target.label, grounding=how, grounding_method=method)
