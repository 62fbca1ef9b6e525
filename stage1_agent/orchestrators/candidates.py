"""Which refinements are still allowed for a bottleneck, shared by every orchestrator backend."""

from __future__ import annotations

from dataclasses import replace

from stage1_agent.intent import Intent
from stage1_agent.memory import MemoryView
from stage1_agent.records import Evaluation, Prompt, Task
from stage1_agent.refinements import BY_KEY, CATALOGUE, SWITCH_PREFIX, Refinement, same_strategy


FUTILE_AFTER = 3  # tries with no gain, across earlier tasks, after which long-term memory rules an edit out
HOPELESS_AFTER = 6  # tries of any edit on a failure mode, none helping: the mode is known not to be fixable here


def futile(memory: MemoryView, task: Task, intent: Intent, lead_mode: str | None, key: str) -> bool:
    """Long-term memory says this edit never helped a clip led by this failure mode (tried >= FUTILE_AFTER
    times, bottleneck never raised), on this embodiment and task kind, or where the kind has too few
    tries yet, on this embodiment: not worth an iteration. Also futile: an edit that already failed on
    this mode while no edit at all ever helped it (>= HOPELESS_AFTER tries), e.g. a target the grounding
    guessed wrong and never brought into view; an edit never tried on the mode stays allowed."""
    if not lead_mode:
        return False
    pair = same_strategy(key)  # mirror-image edits pool their record: which side helped was that scene's geometry
    for scope in (f"{task.embodiment}/{task.category or intent.kind}", task.embodiment):
        wins, tries = (sum(v) for v in zip(*(memory.long_term.outcome(scope, lead_mode, k) for k in pair), strict=True))
        if tries >= FUTILE_AFTER:
            return wins == 0
        if tries and not wins:
            mode_wins, mode_tries = memory.long_term.mode_outcome(scope, lead_mode)
            if mode_tries >= HOPELESS_AFTER and not mode_wins:
                return True
    return False


def allowed(task: Task, prompt: Prompt, bottleneck: str, memory: MemoryView, intent: Intent,
            lead_mode: str | None = None) -> list[Refinement]:
    """Catalogue edits aimed at `bottleneck` that short-term memory has not seen fail (or, if not
    repeatable, seen at all) and long-term memory does not know as futile for the clip's leading
    failure mode, in catalogue order."""
    failed = memory.short_term.failed()
    tried = memory.short_term.tried()
    out = []
    for ref in CATALOGUE:
        if bottleneck not in ref.targets or ref.key in failed or futile(memory, task, intent, lead_mode, ref.key):
            continue
        if ref.key in tried and not ref.repeatable:
            continue
        if sum(e.refinement == ref.key for e in memory.short_term.entries) >= 3:
            continue
        if ref.applicable(prompt, task, intent):
            out.append(ref)
    return out


def switch_options(prompt: Prompt, memory: MemoryView, generators: tuple[str, ...]) -> list[str]:
    tried = memory.short_term.tried()
    return [SWITCH_PREFIX + g for g in generators if g != prompt.generator and SWITCH_PREFIX + g not in tried]


# A latest-clip measurement this close to the target that clip was planned for confirms it (the clip missed
# for another reason, e.g. its route stopped short), so it is no new evidence: about half the judge's
# arrival (0.6 m) and facing (14 deg) tolerances.
REMEASURE_MIN_M = 0.3
REMEASURE_MIN_DEG = 7.0


def _moved(a, b) -> bool:
    """Whether motion plan `b` asks for a materially different goal / turn than `a`."""
    if abs((a.turn_deg or 0.0) - (b.turn_deg or 0.0)) > REMEASURE_MIN_DEG:
        return True
    if None in (a.goal_forward_m, a.goal_left_m, b.goal_forward_m, b.goal_left_m):
        return False
    return float(((a.goal_forward_m - b.goal_forward_m) ** 2 + (a.goal_left_m - b.goal_left_m) ** 2) ** 0.5) > REMEASURE_MIN_M


def remeasured(task: Task, base: Prompt, bottleneck: str, latest: Evaluation, memory: MemoryView, intent: Intent,
               tried: list, lead_mode: str | None = None, latest_prompt: Prompt | None = None) -> tuple[Prompt, str] | None:
    """A measured edit (route size, turn angle) sized by the LATEST clip's measurement, applied to the best
    prompt, when the latest clip was itself made by a measured edit and scored below the best.

    Such a clip was rolled back, but its measurement (where the judge re-located the landmark, in the
    start frame) is new evidence: the landmark seen from a different viewpoint. Throwing it away and
    re-measuring the best clip only reproduces the rolled-back target, so the loop oscillates. Taken only
    when it gives a motion not tried yet on this task and materially different from the target the latest
    clip was planned for (else the measurement only confirms that target), at most 3 times per edit, and
    never an edit long-term memory knows as futile."""
    entries = memory.short_term.entries
    if not entries or latest.scores is None:
        return None
    last = BY_KEY.get(entries[-1].refinement)
    if last is None or last.measured is None:
        return None
    modes = set(latest.critique.failure_modes)
    measurements = latest.critique.measurements or {}
    for ref in CATALOGUE:
        if ref.measured is None or bottleneck not in ref.targets or not modes.intersection(ref.modes):
            continue
        if sum(e.refinement == ref.key for e in entries) >= 3 or futile(memory, task, intent, lead_mode, ref.key):
            continue
        refined = ref.measured(base, measurements)
        if refined is None or refined.motion in tried:
            continue
        if latest_prompt is not None and not _moved(latest_prompt.motion, refined.motion):
            continue
        return replace(refined, edits=(*base.edits, ref.key)), ref.key
    return None
