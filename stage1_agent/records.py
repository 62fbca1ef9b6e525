"""Plain data passed between the loop's roles; no behaviour, so every backend can be swapped freely."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from actionnav.envs.tasks import NavTask

EMBODIMENTS = ("g1", "drone", "wheeled")
SCORE_KEYS = ("PA", "PP", "VQ")


class InputError(ValueError):
    """Input a user gave that cannot be used; the message names it and the fix (the CLIs print it, exit 2)."""


class GenerationFailed(RuntimeError):
    """A generator could not make this attempt's clip; `mode`: the failure mode the task is recorded with."""

    def __init__(self, mode: str, message: str) -> None:
        super().__init__(f"{mode}: {message}")
        self.mode = mode


@dataclass(frozen=True)
class MotionPlan:
    """Structured ego-motion the prompt asks for.

    Text prompts are all a diffusion model reads, but the geometric generators (sim rehearsal,
    ego-motion warping) and the offline judge need the same intent as numbers, so the prompt
    carries both and refinements edit the numbers and the wording together.
    """

    forward: float = 1.0  # signed fraction of the embodiment's forward speed (-1 back .. 1 forward)
    lateral: float = 0.0  # signed fraction of sideways speed, + = left
    turn_deg: float = 0.0  # total yaw change over the clip, + = left (counter-clockwise)
    turn_phase: str = "middle"  # where the turn happens: start | middle | end | throughout
    climb_m: float = 0.0  # altitude change (drone only)
    distance_m: float = 3.0  # path length the clip should cover
    speed_scale: float = 1.0  # multiplier on the planner's / generator's nominal speed
    clearance_m: float | None = None  # requested obstacle clearance; None = planner default
    stop: bool = True  # the clip ends with the robot at rest
    stop_distance_m: float | None = None  # stop this far before the goal / obstacle; None = default
    camera: str = "steady"  # camera dynamics: steady | smooth | handheld
    duration_s: float = 6.0
    seed: int = 0
    # Route geometry grounded in I_0 (grounding.py): goal offset in the start frame, None = unknown.
    goal_forward_m: float | None = None
    goal_left_m: float | None = None
    target: str = ""  # the landmark the route ends at, as the judge looks for it ("red marker")
    grounding: str = ""  # how the geometry was estimated (said out loud in reports)
    # The estimate's method as a key ("range:shelf", "nominal", "corner_guess", "turn_instruction", ...):
    # long-term memory calibrates estimates made the same way only.
    grounding_method: str = ""
    # Heading (deg, start frame, + left) to turn to in place once at the goal; None: wherever the route ends.
    end_heading_deg: float | None = None
    # A point (forward, left; start frame) the route passes first, e.g. where a look saw the goal from; None: none.
    via_m: tuple[float, float] | None = None
    # Points (forward, left; start frame) where an earlier clip of the task was stopped, read from its pixels:
    # the planner takes each for an obstacle, so the next route goes another way.
    blocked_m: tuple[tuple[float, float], ...] = ()
    # Points (forward, left; start frame) on an obstacle's face that a clip's pixels showed (a solid target's
    # floor contact, seen by a look round a corner): the planner's map takes them for seen faces.
    seen_m: tuple[tuple[float, float], ...] = ()
    # The side (+1 left, -1 right) the words say the route passes its obstacle on, and where that obstacle stands
    # (forward, left; start frame; its middle as I_0's depth shows it): the planner keeps off its other side.
    pass_side: int = 0
    passing_m: tuple[float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MotionPlan:
        known = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        for key in ("blocked_m", "seen_m"):
            if known.get(key):
                known[key] = tuple((float(f), float(left)) for f, left in known[key])
        if known.get("passing_m") is not None:
            known["passing_m"] = tuple(float(v) for v in known["passing_m"])
        return cls(**known)

    def with_(self, **changes: Any) -> MotionPlan:
        return replace(self, **changes)


@dataclass(frozen=True)
class Prompt:
    """What a generator receives: wording for diffusion models plus the motion plan for the rest."""

    text: str
    negative: str = ""
    motion: MotionPlan = field(default_factory=MotionPlan)
    descriptors: tuple[str, ...] = ()  # motion / camera descriptors appended by refinements
    generator: str = ""  # generator this prompt targets (set by routing / generator switch)
    edits: tuple[str, ...] = ()  # refinement keys applied so far, in order

    def to_dict(self) -> dict[str, Any]:
        return {
            "text": self.text,
            "negative": self.negative,
            "motion": self.motion.to_dict(),
            "descriptors": list(self.descriptors),
            "generator": self.generator,
            "edits": list(self.edits),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Prompt:
        return cls(
            text=str(data.get("text", "")),
            negative=str(data.get("negative", "")),
            motion=MotionPlan.from_dict(data.get("motion", {})),
            descriptors=tuple(data.get("descriptors", ())),
            generator=str(data.get("generator", "")),
            edits=tuple(data.get("edits", ())),
        )

    def full_text(self) -> str:
        """Prompt text as sent to a text-conditioned model (descriptors folded in)."""
        parts = [self.text.strip(), *self.descriptors]
        return " ".join(p.strip().rstrip(".") + "." for p in parts if p.strip())


@dataclass
class Task:
    """One Stage I request: instruction, first image (and optional goal image), embodiment."""

    task_id: str
    instruction: str
    embodiment: str
    image: np.ndarray | None = None  # (H, W, 3) uint8 first observation I_0
    goal_image: np.ndarray | None = None  # (H, W, 3) uint8 I_g for keyframe interpolation
    sim_task: NavTask | None = None  # the world's task when the task lives in the sim
    category: str = ""  # straight | obstacle | path | turning | ... (for memory keys and reports)
    depth: np.ndarray | None = None  # (H, W) float metres along the view axis: I_0's depth camera, if the robot has one

    def __post_init__(self) -> None:
        if self.embodiment not in EMBODIMENTS:
            raise ValueError(f"embodiment must be one of {EMBODIMENTS}, got {self.embodiment!r}")


@dataclass
class Video:
    """A candidate clip; `info` carries generator facts a judge may use (e.g. sim collisions)."""

    frames: np.ndarray  # (T, H, W, 3) uint8
    fps: int
    generator: str
    info: dict[str, Any] = field(default_factory=dict)
    commands: np.ndarray | None = None  # (T-1, 3) normalised (vx, vy, omega) when known

    def __post_init__(self) -> None:
        if self.frames.ndim != 4 or self.frames.shape[-1] != 3 or self.frames.dtype != np.uint8:
            raise ValueError(f"frames must be (T, H, W, 3) uint8, got {self.frames.shape} "
                             f"{self.frames.dtype}")


@dataclass(frozen=True)
class Scores:
    PA: float
    PP: float
    VQ: float

    @property
    def mean(self) -> float:
        return (self.PA + self.PP + self.VQ) / 3.0

    def as_dict(self) -> dict[str, float]:
        return {"PA": self.PA, "PP": self.PP, "VQ": self.VQ}

    def lowest(self) -> str:
        """Bottleneck: the lowest component; ties break in PA, PP, VQ order (adherence first)."""
        values = self.as_dict()
        return min(SCORE_KEYS, key=lambda k: (values[k], SCORE_KEYS.index(k)))


@dataclass
class Critique:
    """Structured judge output: named failure modes (per score) plus free-form notes."""

    failure_modes: list[str] = field(default_factory=list)
    notes: str = ""
    measurements: dict[str, Any] = field(default_factory=dict)
    # Failure modes that veto acceptance whatever the mean (a rehearsal that collided): named, never
    # averaged away.
    blocking: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"failure_modes": list(self.failure_modes), "notes": self.notes,
                "measurements": self.measurements, "blocking": list(self.blocking)}


@dataclass
class Evaluation:
    scores: Scores | None  # None = the judge's reply was missing / unparseable (never a fake score)
    critique: Critique
    raw: str = ""

    @property
    def missing(self) -> bool:
        return self.scores is None


@dataclass
class IterationRecord:
    """One attempt of the loop; the loop fills in bottleneck, refinement, time and verdict as it goes."""

    iteration: int
    prompt: Prompt
    generator: str
    scores: Scores | None
    critique: Critique
    bottleneck: str | None = None
    refinement: str | None = None  # the step taken from this attempt to the next
    seconds: float = 0.0
    accepted: bool = False
    facts: dict[str, Any] = field(default_factory=dict)  # generator truth (sim: collided, reached_goal)

    def to_dict(self) -> dict[str, Any]:
        return {
            "iteration": self.iteration,
            "prompt": self.prompt.to_dict(),
            "generator": self.generator,
            "scores": None if self.scores is None else self.scores.as_dict(),
            "mean": None if self.scores is None else round(self.scores.mean, 3),
            "critique": self.critique.to_dict(),
            "bottleneck": self.bottleneck,
            "refinement": self.refinement,
            "seconds": round(self.seconds, 4),
            "accepted": self.accepted,
            "facts": self.facts,
        }


@dataclass(frozen=True)
class TaskOutcome:
    """What one finished task teaches long-term memory (`LongTermMemory.record_task`)."""

    embodiment: str
    kind: str
    generator: str  # the generator of the best (else the last) prompt
    passed: bool
    accepted_edits: tuple[str, ...]  # this task's own refinements in that prompt
    tried_edits: tuple[str, ...]
    negative: str  # that prompt's negative prompt
    first_modes: tuple[str, ...] = ()  # failure modes of a rejected first attempt
    fix_outcomes: tuple[tuple[str, str, bool], ...] = ()  # (edit, mode it addressed, removed?)
    primed_edits: tuple[str, ...] = ()  # memory's edits on the first attempt
    first_accepted: bool = False
    edit_outcomes: tuple[tuple[str, str, bool], ...] = ()  # (leading mode, edit, raised the bottleneck?)
    states: tuple[str, ...] = ()  # where the task stood after rejected refinements (`priming.task_states`)
    state_scopes: tuple[str, ...] = ()  # the scopes those states are counted under


@dataclass
class LoopResult:
    task_id: str
    passed: bool
    best_video: Video | None
    best_scores: Scores | None
    best_iteration: int | None
    iterations: list[IterationRecord]
    stopped: str = ""  # why the loop ended before K_max without accepting (empty otherwise)

    @property
    def num_iterations(self) -> int:
        return len(self.iterations)
