"""The failure-mode vocabulary: one table that the judges emit from, the reply parser accepts and the
refinements target, so a mode is named, scored and fixed under one spelling.

Each mode lowers one score (PA prompt adherence, PP physical plausibility, VQ visual quality). `penalty`
is what the offline judges charge for the mode's plain case; None where the charge grows with how bad
the clip is (a `Graded` in the judge that measures it). `emitters` names the modules whose code emits
the mode (checked against their source by the tests); `judged` modes are also offered to VLM judges in
their rubric, in table order, and kept when a reply names them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Axis = Literal["PA", "PP", "VQ"]
METRIC = "evaluators.metric"
ARRIVAL = "evaluators.arrival"
VETO = "veto"


@dataclass(frozen=True)
class FailureMode:
    name: str
    axis: Axis  # the score the mode lowers
    penalty: float | None = None  # fixed charge of its plain case; None = graded by the judge measuring it
    emitters: tuple[str, ...] = ()  # modules (under stage1_agent) that emit it by name
    judged: bool = True  # offered to VLM judges and kept when a reply names it


@dataclass(frozen=True)
class Graded:
    """A penalty that grows with how far past its threshold a measurement is: base + slope * excess,
    capped."""

    base: float
    slope: float
    cap: float

    def __call__(self, excess: float) -> float:
        return float(min(self.cap, self.slope * max(0.0, excess) + self.base))


TABLE: tuple[FailureMode, ...] = (
    # prompt adherence: the ego-motion against what the instruction asks
    FailureMode("wrong_turn", "PA", 65.0, (METRIC,)),
    FailureMode("missing_turn", "PA", 62.0, (METRIC,)),  # no turn where one is asked fails adherence alone
    FailureMode("under_turn", "PA", None, (METRIC, ARRIVAL)),
    FailureMode("over_turn", "PA", None, (METRIC, ARRIVAL)),
    FailureMode("unwanted_turn", "PA", None, (METRIC,)),
    FailureMode("wrong_direction", "PA", 60.0, (METRIC,)),
    FailureMode("missing_translation", "PA", 45.0, (METRIC,)),
    FailureMode("unwanted_translation", "PA", 25.0, (METRIC,)),
    FailureMode("no_stop", "PA", 25.0, (METRIC,)),
    FailureMode("static_video", "PA", 70.0, (METRIC,)),
    FailureMode("scale_mismatch_short", "PA", None, (ARRIVAL,)),
    FailureMode("scale_mismatch_long", "PA", None, (ARRIVAL,)),
    FailureMode("overshoot", "PA"),
    # physical plausibility: what the embodiment and the scene allow
    FailureMode("collision", "PP", 55.0, (METRIC, VETO)),
    FailureMode("near_collision", "PP", 30.0, (METRIC,)),
    FailureMode("obstacle_fixation", "PP", 15.0, (METRIC,)),
    FailureMode("looming_without_stopping", "PP", 25.0, (METRIC,)),
    FailureMode("kinematic_limit", "PP", None, (METRIC,)),
    FailureMode("nonholonomic_violation", "PP", 30.0, (METRIC,)),
    FailureMode("zoom_no_parallax", "PP", 40.0, (METRIC,)),
    FailureMode("implausible_motion", "PP"),
    # visual quality
    FailureMode("flicker", "VQ", None, (METRIC,)),
    FailureMode("jitter", "VQ", None, (METRIC,)),
    FailureMode("motion_blur", "VQ"),
    FailureMode("temporal_incoherence", "VQ", None, (METRIC,)),
    FailureMode("artifacts", "VQ"),
    FailureMode("low_sharpness", "VQ", None, (METRIC,)),
    # where the clip ends against the instruction's landmark (adherence)
    FailureMode("route_stalled", "PA", None, (ARRIVAL,)),  # a miss renamed: blocked on the way, not mis-sized
    FailureMode("wrong_side", "PA", 65.0, (ARRIVAL,)),  # passed the obstacle on the side the words rule out
    FailureMode("target_not_seen", "PA", 65.0, (ARRIVAL,)),
    # the target is one the pixels cannot find (no paint or material names it): arrival is not verified, and
    # an unverified clip is never accepted (it blocks, like a collision), nor refined (nothing says how)
    FailureMode("target_unverified", "PA", 10.0, (ARRIVAL,)),
    # named from the rehearsal's physics facts, which a VLM judge cannot see
    FailureMode("clearance_violation", "PP", None, (VETO,), judged=False),
)
BY_NAME: dict[str, FailureMode] = {m.name: m for m in TABLE}
PENALTY: dict[str, float] = {m.name: m.penalty for m in TABLE if m.penalty is not None}
JUDGED: tuple[str, ...] = tuple(m.name for m in TABLE if m.judged)
UNVERIFIED = "target_unverified"
STALLED = "route_stalled"  # the judge read the clip stop well short of its own plan
BLOCKING: tuple[str, ...] = (UNVERIFIED,)  # judged modes that veto acceptance whatever the mean


def emitted_by(module: str) -> frozenset[str]:
    """The modes the module `module` (e.g. METRIC) emits, by the table's marks."""
    return frozenset(m.name for m in TABLE if module in m.emitters)
