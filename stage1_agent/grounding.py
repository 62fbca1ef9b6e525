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
from dataclasses import dataclass, replace

import numpy as np

from stage1_agent.intent import Intent
from stage1_agent.perception import PAINT, Camera, camera_for, door_colour_ahead, sight
from stage1_agent.records import MotionPlan, Task

NOMINAL_RANGE_M = 4.0  # goal distance assumed when the landmark cannot be located in I_0
PATH_GUESS_M = (3.0, 2.5)  # forward, sideways guess for a route whose goal is round a corner
PATH_GUESS_U_M = (1.5, 4.5)  # ... round two corners the same way (a U: back alongside the way in)
# Where the robot should stop relative to the landmark's visible floor contact: beyond the near edge
# of a floor pad (its centre), short of a solid face (shelves, pallets, boxes) by a comfortable standoff.
# A doorway is an opening: "at the door" is in the doorway, at the floor line of its frame.
STANDOFF_M = {"marker": -0.3, "door": 0.0, "shelf": 0.45, "pallet": 0.45, "box": 0.45}
_KINDS = ("marker", "door", "shelf")
# Unpainted landmarks found by their material instead of a paint colour (perception.MATERIALS).
UNPAINTED = {"pallet": "cardboard", "box": "cardboard"}
# "Stop on the other side" of an obstacle: its footprint along the way (a pallet ~1.1 m, a box stack
# ~0.7 m) and how far past its far face the route is taken to end. The words fix neither, so these are
# priors; the judge checks the clip against the same reading, and the sim's goal may lie elsewhere.
OBSTACLE_DEPTH_M = {"pallet": 1.1, "box": 0.7}
BEYOND_M = 2.0


@dataclass(frozen=True)
class Target:
    """The landmark the instruction ends at (or the obstacle it ends beyond), as far as words alone say."""

    colour: str | None
    kind: str | None
    beyond: bool = False  # the route ends past this obstacle ("... and stop on the other side")
    face_on: bool = False  # a door panel found straight ahead, on the wall the route runs up to

    @property
    def standoff_m(self) -> float:
        """How far short of the sighted floor contact the route stops: a door panel seen face-on is on the
        wall ahead, so the robot stops a solid face's standoff before it, not in it."""
        if self.face_on:
            return STANDOFF_M["shelf"]
        return STANDOFF_M.get(self.kind or "", 0.3)

    @property
    def look(self) -> str | None:
        """What to look for in pixels: the paint colour, else the material of an unpainted kind."""
        return self.colour or UNPAINTED.get(self.kind or "")

    @property
    def label(self) -> str:
        if self.kind == "box" and not self.colour:
            return "stack of boxes"
        return " ".join(w for w in (self.colour, self.kind) if w)


# Landmark nouns an instruction may end at, singular -> kind; kinds outside STANDOFF_M carry no paint or
# material this module can find (tables, beds, chairs, carts, corridor and aisle ends).
_NOUNS = {"marker": "marker", "markers": "marker", "door": "door", "doors": "door", "shelf": "shelf",
          "shelves": "shelf", "pallet": "pallet", "pallets": "pallet", "boxes": "box", "crates": "box",
          "table": "table", "bed": "bed", "chair": "chair", "cart": "cart", "corridor": "corridor_end",
          "aisle": "corridor_end", "hallway": "corridor_end", "desk": "table", "sofa": "sofa"}


def instruction_target(instruction: str) -> Target:
    """The landmark the instruction ends at: the last landmark noun named ("move past the red door ... and
    head to the nearest table" ends at the table, which no colour identifies), with the paint word just
    before it; a pallet / stack of boxes is flagged `beyond` when the route ends on its other side."""
    text = instruction.lower()
    words = re.findall(r"[a-z]+", text)
    for i in range(len(words) - 1, -1, -1):
        kind = _NOUNS.get(words[i])
        if kind is None:
            continue
        colour = next((w for w in reversed(words[max(0, i - 3):i]) if w in PAINT), None)
        if colour is not None:
            return Target(colour, kind if kind in _KINDS else None)
        if kind in UNPAINTED:
            return Target(None, kind, bool(re.search(r"\b(other side|beyond)\b", text)))
        return Target(None, kind)  # a door may still be resolved from I_0 (`resolve_target`); others are not findable
    colour = next((w for w in reversed(words) if w in PAINT), None)  # "... to the red one": a colour alone
    return Target(colour, None)


def named_turns(instruction: str) -> list[int]:
    """The turns an instruction names, in order: +1 left, -1 right."""
    return [1 if w == "left" else -1 for w in re.findall(r"\b(?:turn|bank)\w*\s+(left|right)\b", instruction.lower())]


def route_side(instruction: str) -> int:
    """+1 / -1 when every turn a moving route names goes left / right (so its goal lies to that side of the
    start heading), 0 when it names none or both."""
    sides = set(named_turns(instruction))
    return sides.pop() if len(sides) == 1 else 0


# A sighting this far (deg) to the other side of the start heading than every instructed turn cannot be the
# goal of that route: it is another landmark of the same paint (the first of two shelves, one passed on the way).
WRONG_SIDE_DEG = 3.0


def on_route_side(bearing_deg: float, side: int) -> bool:
    """Whether a landmark at this bearing (deg, + left, from the start heading) can end a route whose turns
    all go to `side` (0 = no constraint)."""
    return not side or bearing_deg * side > -WRONG_SIDE_DEG


def resolve_target(target: Target, first_image: np.ndarray | None, camera: Camera) -> Target:
    """Give a door named without its colour ("the exit door") the paint of the door panel straight ahead in
    I_0. Prompter and judge call this on the same first image, so both look for the same thing."""
    if target.colour or target.kind != "door" or first_image is None:
        return target
    colour = door_colour_ahead(first_image, camera)
    return replace(target, colour=colour, face_on=True) if colour else target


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
    from stage1_agent.vlms.template import first_image

    grounded = ground_plan(plan, parse_instruction(task.instruction), task, first_image(task))
    return plan.with_(goal_forward_m=grounded.goal_forward_m, goal_left_m=grounded.goal_left_m,
                      target=plan.target or grounded.target, grounding_method=grounded.grounding_method,
                      grounding=f"goal from I_0 by the offline grounding (the VLM gave none): {grounded.grounding}")


def ground_plan(plan: MotionPlan, intent: Intent, task: Task, image: np.ndarray | None) -> MotionPlan:
    """Fill the plan's goal offset, turn and target from the instruction and I_0."""
    camera = camera_for(task.embodiment, start_height(task))
    target = resolve_target(instruction_target(task.instruction), image, camera)
    seen = sight(image, target.look, camera) if (image is not None and target.look) else None
    notes: list[str] = []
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
        rng = seen.range_m + OBSTACLE_DEPTH_M.get(target.kind or "", 1.0) + BEYOND_M
        fwd, left = _offset(rng, seen.bearing_deg)
        how = f"{target.label} seen at {seen.bearing_deg:+.0f} deg, {seen.range_m:.2f} m; goal {BEYOND_M:.1f} m past it"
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
    else:
        fwd, left = NOMINAL_RANGE_M * (1.0 if intent.forward >= 0 else -1.0), 0.0
        how = "target not located in I_0: nominal range ahead"
        method = "nominal"
    return plan.with_(goal_forward_m=round(fwd, 3), goal_left_m=round(left, 3), distance_m=round(math.hypot(fwd, left), 3),
                      target=target.label, grounding="; ".join([*notes, how]), grounding_method=method)
