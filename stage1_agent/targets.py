"""What an instruction's words say about where it ends: the landmark, its paint, ordinal and kind, and the
turns on the way. Prompter, depth grounding and judge read the words through this one module."""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np

from stage1_agent.intent import normalise_words, stated_past_m
from stage1_agent.perception import PAINT, Camera, door_colour_ahead
from stage1_agent.perception.aim import BEYOND_M

# Where the robot should stop relative to the landmark's visible floor contact: beyond the near edge
# of a floor pad (its centre), short of a solid face (shelves, pallets, boxes) by a comfortable standoff.
# A doorway is an opening: "at the door" is in the doorway, at the floor line of its frame.
STANDOFF_M = {"marker": -0.3, "door": 0.0, "shelf": 0.45, "pallet": 0.45, "box": 0.45}
_KINDS = ("marker", "door", "shelf")
# Unpainted landmarks found by their material instead of a paint colour (perception.MATERIALS).
UNPAINTED = {"pallet": "cardboard", "box": "cardboard"}
OBSTACLES = ("pallet", "box", "chair", "table", "cart", "bed")  # what a route may end beyond


@dataclass(frozen=True)
class Target:
    """The landmark the instruction ends at (or the obstacle it ends beyond), as far as words alone say."""

    colour: str | None
    kind: str | None
    beyond: bool = False  # the route ends past this obstacle ("... and stop on the other side")
    face_on: bool = False  # a door panel found straight ahead, on the wall the route runs up to
    noun: str | None = None  # the landmark's kind as the words name it, painted or not ("chair", "corridor_end")
    ordinal: int | None = None  # 0: first / nearest, 1: second, ... of the instances that match
    passing: str | None = None  # the obstacle a route goes around on its way ("around the cart to the X")
    past_m: float | None = None  # how far past the obstacle's far face the words say the route ends

    @property
    def standoff_m(self) -> float:
        """How far short of the sighted floor contact the route stops: a door panel seen face-on is on the
        wall ahead, so the robot stops a solid face's standoff before it, not in it."""
        if self.face_on:
            return STANDOFF_M["shelf"]
        return STANDOFF_M.get(self.kind or "", 0.3)

    @property
    def aim_past_m(self) -> float:
        """How far past the obstacle's far face a route that ends beyond it aims: the distance the words state,
        else the middle of the stretch such routes end in."""
        return self.past_m if self.past_m is not None else 0.5 * (BEYOND_M[0] + BEYOND_M[1])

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
          "shelves": "shelf", "pallet": "pallet", "pallets": "pallet", "box": "box", "boxes": "box", "crate": "box",
          "crates": "box",
          "table": "table", "bed": "bed", "chair": "chair", "cart": "cart", "corridor": "corridor_end",
          "aisle": "corridor_end", "hallway": "corridor_end", "desk": "table", "sofa": "sofa"}


_ORDINALS = {"first": 0, "nearest": 0, "closest": 0, "second": 1, "third": 2}
_AROUND = re.compile(r"\b(?:around|past|avoid|bypass|clear of)\s+the\s+(?:stack of\s+)?([a-z]+)")
# "... and stop on the other side", "halt past it", "stop once you are behind it": the route ends beyond the obstacle
_BEYOND = re.compile(r"\b(?:other side|far side|beyond)\b|\b(?:stop|halt|end|wait)\w*\s+(?:\w+\s+){0,3}?(?:past|behind)\s+(?:it|them)\b")


def instruction_target(instruction: str) -> Target:
    """The landmark the instruction ends at: the last landmark noun named ("move past the red door ... and
    head to the nearest table" ends at the table, which no colour identifies), with the paint word and the
    ordinal just before it; a pallet / stack of boxes is flagged `beyond` when the route ends on its other
    side, and an obstacle gone around on the way is kept as `passing`."""
    text = instruction.lower()
    words = re.findall(r"[a-z]+", text)
    around = _AROUND.search(text)
    passing = _NOUNS.get(around.group(1)) if around else None
    for i in range(len(words) - 1, -1, -1):
        kind = _NOUNS.get(words[i])
        if kind is None:
            continue
        before = words[max(0, i - 4):i]
        colour = next((w for w in reversed(before) if w in PAINT), None)
        ordinal = next((_ORDINALS[w] for w in reversed(before) if w in _ORDINALS), None)
        if ordinal is None:  # "the pallet that is closest", "the shelf nearest to you"
            ordinal = next((_ORDINALS[w] for w in words[i + 1:i + 4] if w in ("nearest", "closest")), None)
        common = {"noun": kind, "ordinal": ordinal, "passing": passing if passing != kind else None}
        if colour is not None:
            return Target(colour, kind if kind in _KINDS else None, **common)
        if kind in OBSTACLES:
            past = stated_past_m(text)
            return Target(None, kind, past is not None or bool(_BEYOND.search(text)), past_m=past, **common)
        return Target(None, kind, **common)  # a door may still be resolved from I_0 (`resolve_target`)
    colour = next((w for w in reversed(words) if w in PAINT), None)  # "... to the red one": a colour alone
    return Target(colour, None, passing=passing)


def named_turns(instruction: str) -> list[int]:
    """The turns an instruction names, in order: +1 left, -1 right."""
    return [1 if w == "left" else -1 for w in re.findall(r"\b(?:turn|bank|rotat|pivot|spin)\w*\s+(left|right)\b",
                                                              normalise_words(instruction))]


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


def resolve_target(target: Target, image: np.ndarray | None, camera: Camera) -> Target:
    """Give a door named without its colour ("the exit door") the paint of the door panel straight ahead in
    I_0. Prompter and judge call this on the same first image, so both look for the same thing."""
    if target.colour or target.kind != "door" or image is None:
        return target
    colour = door_colour_ahead(image, camera)
    return replace(target, colour=colour, face_on=True) if colour else target
