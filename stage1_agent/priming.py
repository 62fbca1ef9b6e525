"""Long-term memory applied to a task's first attempt (paper: M_LT feeds the first prompt, step 3.1).

Two kinds of evidence, both general rather than tied to task ids:
* strategies that rescued tasks of the same (embodiment, kind, generator);
* failure modes that keep showing up on first attempts of this embodiment (or embodiment/kind),
  paired with the edit that most often removed that mode, learned on this embodiment or, failing
  that, on any embodiment. A clearance or stop-distance setting that cured `near_collision` on one
  obstacle task is thus tried up-front on the next task likely to hit the same problem.
A priming that keeps failing to give an accepted first attempt is dropped (`primed` counts).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from stage1_agent.intent import Intent, parse_instruction
from stage1_agent.memory import LongTermMemory
from stage1_agent.records import Prompt, Task
from stage1_agent.refinements import BY_KEY, apply_refinement, scale_goal


@dataclass(frozen=True)
class PrimingPolicy:
    limit: int = 3  # edits applied up-front at most
    min_incidence: float = 0.2  # share of earlier first attempts showing a mode before it is pre-empted
    min_tasks: int = 3  # earlier tasks of the scope needed before incidence is trusted
    min_fix_rate: float = 0.5  # wins / tries an edit needs at removing the mode
    # An edit is applied up-front only on evidence from at least two earlier tasks: one rescue may be
    # that task's luck, and a primed edit that does not fit costs the next task an iteration.
    min_wins: int = 2
    min_calibration: int = 3  # accepted tasks of a scope before its distance / turn calibration is applied
    min_calibration_change: float = 0.1  # smaller corrections are within the judge's tolerance: not applied
    max_calibration_spread: float = 0.2  # std of log(accepted / estimated) above this = estimates disagree, not applied
    # A first estimate that is a guess from the words alone (no sighting in I_0: a nominal range, a corner
    # guess, an instructed turn whose target is out of view) carries no information of its own, so the
    # typical accepted value of earlier tasks is the better first guess even when those values spread more.
    max_guess_spread: float = 0.4
    # Most of the scope's tasks must have needed a correction the same way (not one outlier among estimates
    # that were right): the mean of few log-ratios is pulled by a single wrong-landmark task.
    min_calibration_agreement: float = 0.5
    # A state (how many iterations a task has used unaccepted; the best clip's leading failure mode) from
    # which the chance of acceptance estimated from earlier tasks in it ((rescued + 1) / (tasks + 2)) is
    # below this is a known dead end: the loop returns its best clip instead of spending the rest of K_max.
    # So 0 rescues need at least 9 tasks. Tasks a scope (embodiment/kind/grounding method, embodiment/kind,
    # embodiment) needs before it decides:
    min_rescue_share: float = 0.1
    dead_end_tasks: tuple[int, int, int] = (3, 5, 8)


def _trusted(wins: int, tries: int, rate: float, min_wins: int = 1) -> bool:
    return wins >= min_wins and wins >= rate * tries


def _pays_off(memory: LongTermMemory, embodiment: str, key: str) -> bool:
    """Whether first attempts primed with `key` have been accepted at least as often as half of them, and as
    often as first attempts memory left alone (the rate a priming has to beat; most of them pass)."""
    pw, pt = memory.primed_record(embodiment, key)
    if pt < 2:
        return True
    bw, bt = memory.first_attempt_record(embodiment)
    base = bw / bt if bt >= 5 else 0.5
    return _trusted(pw, pt, max(0.5, base))


def _frequent_modes(memory: LongTermMemory, task: Task, kind: str, policy: PrimingPolicy) -> list[str]:
    """Modes common on first attempts in the narrowest scope with enough evidence, most common first."""
    for scope in (f"{task.embodiment}/{kind}", task.embodiment):
        counts, n = memory.incidence(scope)
        if n >= policy.min_tasks:
            rows = [(c / n, m) for m, c in counts.items() if c / n >= policy.min_incidence]
            return [m for _, m in sorted(rows, key=lambda r: (-r[0], r[1]))]
    return []


def _best_fix(memory: LongTermMemory, task: Task, mode: str, prompt: Prompt, intent: Intent, policy: PrimingPolicy) -> str | None:
    for embodiment in (task.embodiment, None):  # own embodiment first, then what worked anywhere
        rows = [(w / max(t, 1), w, k) for k, (w, t) in memory.fixes(embodiment, mode).items()
                if k in BY_KEY and BY_KEY[k].primable and _trusted(w, t, policy.min_fix_rate, policy.min_wins)]
        for _, _, key in sorted(rows, key=lambda r: (-r[0], -r[1], r[2])):
            if not _pays_off(memory, task.embodiment, key):
                continue  # primed before and did not pay off
            if BY_KEY[key].applicable(prompt, task, intent):
                return key
    return None


def prime_from_memory(prompt: Prompt, task: Task, memory: LongTermMemory, policy: PrimingPolicy) -> tuple[Prompt, tuple[str, ...]]:
    """The first prompt with memory's edits applied, and the keys applied (in order)."""
    intent = parse_instruction(task.instruction)
    kind = task.category or intent.kind
    chosen: list[str] = []
    for key, wins, tries in memory.strategies(task.embodiment, kind, prompt.generator):
        if key in BY_KEY and BY_KEY[key].primable and _trusted(wins, tries, 0.5, policy.min_wins) \
                and _pays_off(memory, task.embodiment, key):
            chosen.append(key)
    for mode in _frequent_modes(memory, task, kind, policy):
        key = _best_fix(memory, task, mode, prompt, intent, policy)
        if key is not None and key not in chosen:
            chosen.append(key)
    applied: list[str] = []
    for key in chosen[: policy.limit]:
        prompt = apply_refinement(prompt, key, intent)
        applied.append(key)
    return prompt, tuple(applied)


GUESS_METHODS = ("nominal", "corner_guess", "u_turn_guess", "turn_instruction")


def is_guess(method: str) -> bool:
    """Whether a grounding method guessed from the words alone (nothing located in I_0; a corner guess that
    turns at a way off I_0's depth shows, `corner_guess:opening`, read the image)."""
    head, _, tail = (method or "").partition(":")
    return head in GUESS_METHODS and tail != "opening"


def calibration_scope(embodiment: str, kind: str, method: str) -> str:
    """Calibrations are kept per embodiment, task kind AND the way the estimate was made: a floor-range
    sighting of a shelf, a nominal guess and a corner guess err in unrelated ways, so they are never pooled."""
    return f"{embodiment}/{kind}/{method or 'unknown'}"


def calibrate_from_memory(prompt: Prompt, task: Task, memory: LongTermMemory, policy: PrimingPolicy) -> Prompt:
    """Apply the learned correction of first estimates made the same way (embodiment, kind, grounding
    method): "floor ranges of shelves on this robot come out X % short". Only a consistent correction
    (enough accepted tasks, small spread) is applied; with no reliable data the first attempt is exactly
    the no-memory one."""
    kind = task.category or parse_instruction(task.instruction).kind
    m = prompt.motion
    notes: list[str] = []
    if m.goal_forward_m is not None and (m.goal_forward_m or m.goal_left_m):
        factor, n = _scoped(memory, task.embodiment, kind, m.grounding_method, "distance", policy)
        if n and abs(factor - 1.0) > policy.min_calibration_change:
            prompt = scale_goal(prompt, float(min(max(factor, 0.5), 2.0)))
            notes.append(f"distance x{factor:.2f} (memory, {n} tasks)")
    if m.goal_forward_m is not None and m.turn_deg and not (m.goal_forward_m or m.goal_left_m):
        factor, n = _scoped(memory, task.embodiment, kind, m.grounding_method, "turn", policy)
        if n and abs(factor - 1.0) > policy.min_calibration_change:
            prompt = replace(prompt, motion=prompt.motion.with_(turn_deg=round(m.turn_deg * min(max(factor, 0.5), 2.0), 1)))
            notes.append(f"turn x{factor:.2f} (memory, {n} tasks)")
    if notes:
        g = prompt.motion.grounding
        prompt = replace(prompt, motion=prompt.motion.with_(grounding="; ".join([g, *notes]) if g else "; ".join(notes)))
    return prompt


def _scoped(memory: LongTermMemory, embodiment: str, kind: str, method: str, quantity: str,
            policy: PrimingPolicy) -> tuple[float, int]:
    factor, n, spread = memory.calibration_stats(calibration_scope(embodiment, kind, method), quantity)
    limit = policy.max_guess_spread if is_guess(method) else policy.max_calibration_spread
    agreement = memory.calibration_agreement(calibration_scope(embodiment, kind, method), quantity)
    if n >= policy.min_calibration and spread <= limit and (agreement is None or agreement > policy.min_calibration_agreement):
        return factor, n
    return 1.0, 0


def state_scopes(embodiment: str, kind: str, method: str) -> tuple[str, ...]:
    """Where a task's states are counted, narrowest first: embodiment/kind/grounding method, embodiment/kind,
    embodiment."""
    return (f"{embodiment}/{kind}/{method or 'unknown'}", f"{embodiment}/{kind}", embodiment)


def task_states(iteration: int, lead_mode: str | None) -> tuple[str, str]:
    """The states of a task whose best clip is still rejected after `iteration`: how far the loop has got,
    and the best clip's leading failure mode."""
    return f"after:{iteration}", f"mode:{lead_mode or 'none'}"


def dead_end(memory: LongTermMemory, embodiment: str, kind: str, method: str, state: str, policy: PrimingPolicy) -> str | None:
    """Why `state` is a known dead end, or None: the chance that a task in it is still accepted, estimated
    from the earlier tasks in it, is below `min_rescue_share`. Scopes are read narrowest first: rescues in a
    narrow scope keep the loop going whatever a broader count says; a scope without enough tasks to be
    sure defers to the broader one."""
    for scope, need in zip(state_scopes(embodiment, kind, method), policy.dead_end_tasks, strict=True):
        rescued, tasks = memory.recovery(scope, state)
        if rescued and (tasks < need or rescued >= policy.min_rescue_share * tasks):
            return None  # tasks like this one were rescued from here
        # Laplace's rule of succession: 0 rescues in n tasks is a chance of 1 / (n + 2), not zero.
        if tasks >= need and (rescued + 1) / (tasks + 2) < policy.min_rescue_share:
            return f"{rescued} of {tasks} earlier {scope} tasks in state '{state}' were accepted in the end"
    return None
