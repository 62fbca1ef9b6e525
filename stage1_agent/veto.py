"""Hard safety veto on acceptance: a rehearsal that collided is never an accepted clip.

The paper's rule accepts a clip when mean(PA, PP, VQ) >= tau. Averaging lets a clip whose rehearsal
drove into an obstacle (PP ~45) pass on PA = VQ = 100, so a collision, or a clearance below the safety
margin, is a named failure mode that *blocks* acceptance whatever the mean (rules.md, rule 7a). It reads
only the rehearsal's physics facts (`collided`, `min_clearance`), which PP may use; never whether the
task's goal was reached. Clips from generators without a rehearsal carry no such facts and are judged
by tau alone.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from stage1_agent.records import Critique, Evaluation

COLLISION = "collision"
CLEARANCE = "clearance_violation"
DEFAULT_MARGIN_M = 0.005  # closer than this (5 mm) to a solid obstacle counts as touching it


def veto_modes(info: dict[str, Any], margin_m: float = DEFAULT_MARGIN_M) -> list[str]:
    """Blocking failure modes of a clip from its rehearsal facts (empty when it has none)."""
    modes = []
    if info.get("collided"):
        modes.append(COLLISION)
    clearance = info.get("min_clearance")
    if not info.get("collided") and clearance is not None and math.isfinite(float(clearance)) and float(clearance) < margin_m:
        modes.append(CLEARANCE)
    return modes


def apply_veto(ev: Evaluation, info: dict[str, Any], margin_m: float = DEFAULT_MARGIN_M) -> Evaluation:
    """The evaluation with the veto's modes named (first) and marked blocking; scores untouched."""
    if ev.scores is None:
        return ev
    blocking = veto_modes(info, margin_m)
    if not blocking:
        return ev
    c = ev.critique
    modes = [*blocking, *(m for m in c.failure_modes if m not in blocking)]
    notes = f"vetoed ({', '.join(blocking)}: rehearsal not safe, blocks acceptance); {c.notes}"
    return replace(ev, critique=Critique(modes, notes, dict(c.measurements), sorted(set(c.blocking) | set(blocking))))


def accepts(ev: Evaluation, tau: float) -> bool:
    """Acceptance: the paper's tau rule, unless a blocking failure mode vetoes it."""
    return ev.scores is not None and ev.scores.mean >= tau and not ev.critique.blocking
