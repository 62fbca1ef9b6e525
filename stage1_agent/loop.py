"""Algorithm 1: route, prompt, generate, evaluate, accept or refine the bottleneck, at most K_max times."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from stage1_agent.failure_modes import STALLED, UNVERIFIED
from stage1_agent.explore import EXPLORE, exploration, look_result, plan_after_look
from stage1_agent.intent import Intent, parse_instruction
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermEntry, ShortTermMemory, load_rules
from stage1_agent.priming import (PrimingPolicy, calibrate_from_memory, calibration_scope, dead_end,
                                  prime_from_memory, state_scopes, task_states)
from stage1_agent.orchestrators.candidates import remeasured
from stage1_agent.protocols import Evaluator, Orchestrator, PromptVLM, VideoGenerator
from stage1_agent.records import (Critique, Evaluation, GenerationFailed, IterationRecord, LoopResult,
                                  MotionPlan, Prompt, Task, TaskOutcome, Video)
from stage1_agent.refinements import BY_KEY, SWITCH_PREFIX, apply_refinement
from stage1_agent.residency import release_others
from stage1_agent.routing import route
from stage1_agent.veto import DEFAULT_MARGIN_M, accepts, apply_veto
from stage1_agent.vlms.motion_text import describe

log = logging.getLogger(__name__)
FACT_KEYS = ("collided", "reached_goal", "success", "min_clearance", "conditioned_on")
NOT_UNDERSTOOD = "instruction_not_understood"  # the failure mode of a task whose instruction no rule reads
DROP_MEMORY = "drop_memory"  # the step back from memory's first attempt to the plain one
# When no clip of a route passes, a refinement's clip is returned over the first plan's only when the judge scores
# it this much higher: the judge reads a route's length from the floor's flow, which is off by a tenth of a
# walk either way, and refinements chasing that reading moved right first routes off their goal.
REPLACE_FIRST_MARGIN = 15.0


@dataclass(frozen=True)
class LoopConfig:
    tau: float = 80.0  # accept when mean(PA, PP, VQ) >= tau
    k_max: int = 5
    seed: int = 0
    use_long_term_memory: bool = True  # False = every task starts from an empty memory
    evaluator_retries: int = 2  # extra evaluations when the judge's reply does not parse
    max_primed_edits: int = 3  # long-term strategies applied up-front to the first attempt
    # rehearsal clearance below this (or a collision) blocks acceptance
    veto_clearance_m: float = DEFAULT_MARGIN_M

    @property
    def priming(self) -> PrimingPolicy:
        return PrimingPolicy(limit=self.max_primed_edits)


@dataclass(frozen=True)
class _Best:
    rank: tuple[bool, float]  # (not vetoed, mean): a vetoed clip never outranks a safe one
    iteration: int
    prompt: Prompt
    evaluation: Evaluation


def _stalled(b: _Best) -> bool:
    return STALLED in b.evaluation.critique.failure_modes


def _returned(search: "_Search") -> tuple[_Best | None, Video | None]:
    """The clip the loop returns: the best, except that a route with no clip passing keeps its first plan's clip
    unless a later one is as safe and scores REPLACE_FIRST_MARGIN higher, or the first stalled (the judge read it
    stop well short of its plan, as a route that runs into something does) and the best did not."""
    best, first = search.best, search.first
    if search.passed or best is None or first is None or not search.intent.moves:
        return best, search.best_video
    if _stalled(first) and not _stalled(best):
        return best, search.best_video
    if first.rank[0] >= best.rank[0] and best.rank[1] < first.rank[1] + REPLACE_FIRST_MARGIN:
        return first, search.first_video
    return best, search.best_video


@dataclass
class _Search:
    """One task's way through the loop, kept apart from the loop so that one loop can serve many tasks."""

    task: Task
    intent: Intent
    kind: str  # the task kind memory keys by
    memory: MemoryView
    usable: tuple[str, ...]  # the generators a refinement may switch to
    estimate: MotionPlan  # the first estimate from I_0, before memory corrects it
    primed: tuple[str, ...] = ()  # memory's edits on the first attempt
    fallback: Prompt | None = None  # the first attempt without them, tried when the primed one fails
    records: list[IterationRecord] = field(default_factory=list)
    best: _Best | None = None
    best_video: Video | None = None
    first: _Best | None = None  # the first clip judged (exploring clips are not judged)
    first_video: Video | None = None
    passed: bool = False
    states: list[str] = field(default_factory=list)  # where the task stood after each rejected refinement
    stopped: str = ""

    @property
    def long_term(self) -> LongTermMemory:
        return self.memory.long_term

    @property
    def explored(self) -> int:
        """1 when the first record is an exploring clip (not a candidate), else 0."""
        return int(bool(self.records) and self.records[0].refinement == EXPLORE)


class ImaginationLoop:
    """One instance serves many tasks; long-term memory persists across them, short-term does not."""

    def __init__(
        self,
        generators: Mapping[str, VideoGenerator],
        vlm: PromptVLM,
        evaluator: Evaluator,
        orchestrator: Orchestrator,
        long_term: LongTermMemory | None = None,
        rules: str | None = None,
        config: LoopConfig = LoopConfig(),
    ) -> None:
        if not generators:
            raise ValueError("at least one generator is required")
        self.generators = dict(generators)
        self.vlm, self.evaluator, self.orchestrator = vlm, evaluator, orchestrator
        self.long_term = long_term if long_term is not None else LongTermMemory(None)
        self.rules = rules if rules is not None else load_rules()
        self.config = config

    @property
    def components(self) -> list:
        """Every backend of the loop (prompter, generators, judge, orchestrator)."""
        return [self.vlm, *self.generators.values(), self.evaluator, self.orchestrator]

    def _evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        release_others(self.evaluator, self.components)
        ev = self.evaluator.evaluate(task, video, prompt)
        for _ in range(self.config.evaluator_retries):
            if not ev.missing:
                break
            log.warning("evaluator reply for %s did not parse; retrying", task.task_id)
            ev = self.evaluator.evaluate(task, video, prompt)
        return ev

    def run(self, task: Task, *, flush: bool = True) -> LoopResult:
        """Imagine `task`; with `flush=False` the caller writes the result first and then calls `flush()`,
        so that a memory file that cannot be written never costs a finished task."""
        intent = parse_instruction(task.instruction)
        readers = [c.name for c in (self.vlm, self.evaluator) if getattr(c, "rule_based", False)]
        if not intent.understood and readers:
            why = (f"{NOT_UNDERSTOOD}: the offline parser used by {' and '.join(readers)} reads English "
                   f"motion instructions and found none in {task.instruction!r}; rephrase it, or use a VLM "
                   "prompter and judge")
            log.warning("%s: %s", task.task_id, why)
            return LoopResult(task.task_id, False, None, None, None, [], stopped=why)
        search, prompt = self._start(task, intent)
        for iteration in range(1 + len(search.records), self.config.k_max + 1):
            start = time.perf_counter()
            ev = self._attempt(search, prompt, iteration)
            stop = ev is None or search.passed
            following = None if stop else self._next_prompt(search, prompt, ev, iteration)
            search.records[-1].seconds = time.perf_counter() - start
            if following is None:
                break
            prompt = following
        if not search.passed and not search.stopped:
            search.stopped = f"k_max: {len(search.records)} iterations without a pass"
        best = search.best
        self._remember(search, best.prompt if best is not None else prompt)
        if flush:
            search.long_term.flush()
        returned, video = _returned(search)
        return LoopResult(
            task_id=task.task_id,
            passed=search.passed,
            best_video=video,
            best_scores=None if returned is None else returned.evaluation.scores,
            best_iteration=None if returned is None else returned.iteration,
            iterations=search.records,
            stopped=search.stopped,
        )

    def _start(self, task: Task, intent: Intent) -> tuple[_Search, Prompt]:
        """Route, build the first prompt, and let long-term memory calibrate and prime it."""
        cfg = self.config
        long_term = self.long_term if cfg.use_long_term_memory else LongTermMemory(None)
        memory = MemoryView(rules=self.rules, long_term=long_term, short_term=ShortTermMemory())
        usable = tuple(n for n, g in self.generators.items() if g.supports(task))
        generator = route(task, self.generators, long_term if cfg.use_long_term_memory else None)
        release_others(self.vlm, self.components)  # one large model on the accelerator at a time
        prompt = replace(self.vlm.build_prompt(task, generator, memory), generator=generator)
        looked = self._look(task, intent, prompt)
        if looked is not None:
            prompt, record = looked
        search = _Search(task, intent, task.category or intent.kind, memory, usable, estimate=prompt.motion)
        if looked is not None:
            search.records.append(record)
        if cfg.use_long_term_memory:
            # A wrong calibration shows up as a measured route-size miss that the judge's correction fixes;
            # a primed edit that does not fit this task has no such correction, hence the fallback.
            prompt = calibrate_from_memory(prompt, task, long_term, cfg.priming)
            unprimed = prompt
            prompt, search.primed = prime_from_memory(prompt, task, long_term, cfg.priming)
            search.fallback = unprimed if search.primed else None
        return search, prompt

    def _look(self, task: Task, intent: Intent, prompt: Prompt) -> tuple[Prompt, IterationRecord] | None:
        """Look before you plan (`explore`): when the first plan could not see its target, render an exploring
        clip, find the target in it and plan from I_0 again. (new first prompt, the exploration's record), or
        None when there is nothing to explore or the look found nothing (the first plan stands)."""
        looking = exploration(prompt, intent, task)
        if looking is None:
            return None
        gen = self.generators[looking.generator]
        release_others(gen, self.components)
        start = time.perf_counter()
        try:
            video = gen.generate(task, looking, seed=self.config.seed + looking.motion.seed)
        except GenerationFailed as err:
            log.warning("%s: exploration failed: %s", task.task_id, err)
            return None
        found = look_result(task, video, looking)
        note = found[1] if found else "target not found in the exploring clip; the first plan stands"
        record = IterationRecord(iteration=1, prompt=looking, generator=looking.generator, scores=None,
                                 critique=Critique([EXPLORE], note), refinement=EXPLORE,
                                 seconds=time.perf_counter() - start)
        if found is None:
            return prompt, record
        plan = plan_after_look(prompt.motion, found[0])
        return replace(prompt, text=describe(plan, task.embodiment), motion=plan), record

    def _attempt(self, search: _Search, prompt: Prompt, iteration: int) -> Evaluation | None:
        """Generate and judge one clip, record it, keep it if it is the best so far (None: no clip came)."""
        task, cfg = search.task, self.config
        gen = self.generators[prompt.generator]
        release_others(gen, self.components)
        try:
            video = gen.generate(task, prompt, seed=cfg.seed + prompt.motion.seed)
        except GenerationFailed as err:  # no clip: this attempt fails with its named mode, and the task too
            critique = Critique([err.mode], str(err))
            search.records.append(IterationRecord(iteration=iteration, prompt=prompt,
                                                  generator=prompt.generator, scores=None, critique=critique))
            search.stopped = str(err)
            log.warning("%s: %s", task.task_id, err)
            return None
        # A rehearsal's physics facts veto unsafe clips only with the oracle judge: a real generator has none.
        facts_for_veto = video.info if getattr(self.evaluator, "use_sim_facts", False) else {}
        ev = apply_veto(self._evaluate(task, video, prompt), facts_for_veto, cfg.veto_clearance_m)
        facts = {k: video.info[k] for k in FACT_KEYS if k in video.info}
        record = IterationRecord(iteration=iteration, prompt=prompt, generator=prompt.generator,
                                 scores=ev.scores, critique=ev.critique, facts=facts)
        search.records.append(record)
        if ev.scores is None:  # a missing verdict is never turned into a score
            record.critique = Critique(["evaluator_missing"], ev.critique.notes)
            return ev
        search.memory.short_term.resolve_last(ev.scores.as_dict(), tuple(ev.critique.failure_modes))
        rank = (not ev.critique.blocking, ev.scores.mean)
        if search.best is None or rank > search.best.rank:
            search.best, search.best_video = _Best(rank, iteration, prompt, ev), video
        if search.first is None:
            search.first, search.first_video = _Best(rank, iteration, prompt, ev), video
        if accepts(ev, cfg.tau):
            record.accepted = search.passed = True
        return ev

    def _next_prompt(self, search: _Search, prompt: Prompt, ev: Evaluation, iteration: int) -> Prompt | None:
        """What the rejected attempt `prompt` leads to: a new seed, memory's fallback, or a bottleneck-first
        refinement of the best prompt so far (a failed edit is rolled back); None when the task stops."""
        record, last = search.records[-1], iteration == self.config.k_max
        if ev.scores is None:
            record.refinement = "reseed"
            return apply_refinement(prompt, "reseed", search.intent)
        assert search.best is not None and search.best.evaluation.scores is not None
        base_ev = search.best.evaluation
        record.bottleneck = base_ev.scores.lowest()
        if iteration == 1 + search.explored and search.fallback is not None and not last:
            # Memory primed this first attempt with edits from other tasks and it was rejected: they may
            # not fit this one, so the next attempt goes without them (never more than this one iteration
            # behind the unprimed loop); the better of the two is refined after.
            record.refinement = DROP_MEMORY
            return search.fallback
        if last:
            return prompt
        if set(base_ev.critique.failure_modes) <= {UNVERIFIED}:
            # Nothing is wrong that the judge can see, and nothing it could see would confirm the target:
            # no refinement can change that, so the search stops with the clip unaccepted.
            search.stopped = "target cannot be verified from the clip's pixels"
            return None
        why = self._known_dead_end(search, iteration)
        if why:
            search.stopped = f"memory: {why}"
            log.info("%s: stopping after iteration %d (%s)", search.task.task_id, iteration, search.stopped)
            return None
        step = self._refine(search, prompt, ev, iteration)
        if step is None:
            search.stopped = "no untried refinement left"
            log.info("%s: no untried refinement left after iteration %d", search.task.task_id, iteration)
            return None
        return step

    def _known_dead_end(self, search: _Search, iteration: int) -> str | None:
        """Why long-term memory knows the state this task is now in as one tasks are not rescued from."""
        # memory's dropped first attempt is not a step of this task's own search
        first = search.explored
        dropped = int(len(search.records) > first + 1 and search.records[first].refinement == DROP_MEMORY)
        iteration -= first  # an exploring clip is not a step of the search either
        if iteration - dropped <= 1:
            return None
        assert search.best is not None
        now = task_states(iteration - dropped, _lead(search.best.evaluation))
        search.states += now
        if not self.config.use_long_term_memory:
            return None
        emb, method, policy = search.task.embodiment, search.estimate.grounding_method, self.config.priming
        whys = (dead_end(search.long_term, emb, search.kind, method, st, policy) for st in now)
        return next((why for why in whys if why), None)

    def _refine(self, search: _Search, prompt: Prompt, ev: Evaluation, iteration: int) -> Prompt | None:
        """The next prompt from the best one: re-measured by the latest clip, else the orchestrator's step."""
        assert search.best is not None and search.best.evaluation.scores is not None
        base_prompt, base_ev = search.best.prompt, search.best.evaluation
        bottleneck, memory = base_ev.scores.lowest(), search.memory
        step = None
        if search.best.iteration != iteration:
            # The latest clip came out worse than the best and is rolled back, but a measurement it
            # carries (the landmark seen from its viewpoint) still sizes the next measured edit.
            step = remeasured(search.task, base_prompt, bottleneck, ev, memory, search.intent,
                              [r.prompt.motion for r in search.records], _lead(base_ev), prompt)
        if step is None:
            step = self.orchestrator.refine(search.task, base_prompt, bottleneck, base_ev, memory,
                                            search.usable)
        if step is None:
            return None
        refined, key = step
        search.records[-1].refinement = key
        fixes = BY_KEY[key].modes if key in BY_KEY else ()
        addressed = tuple(m for m in base_ev.critique.failure_modes if m in fixes)
        before = float(base_ev.scores.as_dict()[bottleneck])
        memory.short_term.add(ShortTermEntry(iteration, key, bottleneck, before, modes=addressed,
                                             lead_mode=_lead(base_ev) or ""))
        return refined

    def _remember(self, search: _Search, final_prompt: Prompt) -> None:
        """What this task teaches long-term memory (`final_prompt`: the best prompt, else the last tried)."""
        task, records, short_term = search.task, search.records, search.memory.short_term
        first = records[search.explored] if len(records) > search.explored else None
        search.long_term.record_task(TaskOutcome(
            embodiment=task.embodiment,
            kind=search.kind,
            generator=final_prompt.generator,
            passed=search.passed,
            # Strategies are what this task's own refinements found; primed edits are scored by `primed` only
            # (crediting them as strategies whenever the task passed anyway would make priming feed itself).
            accepted_edits=tuple(e for e in _own_edits(final_prompt.edits, search.primed)
                                 if not e.startswith(SWITCH_PREFIX)),
            tried_edits=tuple(sorted(short_term.tried())),
            negative=final_prompt.negative,
            # Only modes that cost a first attempt are worth pre-empting on later tasks.
            first_modes=tuple(first.critique.failure_modes) if first and first.scores is not None
            and not first.accepted else (),
            fix_outcomes=short_term.fix_outcomes(),
            primed_edits=search.primed,
            first_accepted=bool(first and first.accepted),
            edit_outcomes=short_term.edit_outcomes(),
            states=tuple(search.states),
            state_scopes=state_scopes(task.embodiment, search.kind, search.estimate.grounding_method),
        ))
        if search.passed:
            _record_calibration(search.long_term, task, search.kind, search.estimate, final_prompt.motion)

    def flush(self) -> None:
        """Write what the tasks run so far taught the long-term memory into its file."""
        if self.config.use_long_term_memory:
            self.long_term.flush()


def _own_edits(edits: tuple[str, ...], primed: tuple[str, ...]) -> tuple[str, ...]:
    """The edits this task's refinements made (a prompt that kept memory's primed edits starts with them)."""
    return edits[len(primed):] if primed and edits[:len(primed)] == primed else edits


def _lead(ev: Evaluation) -> str | None:
    return ev.critique.failure_modes[0] if ev.critique.failure_modes else None


def _record_calibration(memory: LongTermMemory, task: Task, kind: str, first: MotionPlan,
                        final: MotionPlan) -> None:
    """How far the accepted route's length / turn was from the first I_0 estimate, kept per embodiment,
    kind and grounding method (how that estimate was made)."""
    if first.goal_forward_m is None or final.goal_forward_m is None:
        return
    d0 = (first.goal_forward_m ** 2 + first.goal_left_m ** 2) ** 0.5
    d1 = (final.goal_forward_m ** 2 + final.goal_left_m ** 2) ** 0.5
    ratios = {}
    if d0 > 0.5 and d1 > 0.3:
        ratios["distance"] = d1 / d0
    elif d0 == 0 and first.turn_deg and final.turn_deg and (first.turn_deg > 0) == (final.turn_deg > 0):
        ratios["turn"] = final.turn_deg / first.turn_deg
    scope = calibration_scope(task.embodiment, kind, first.grounding_method)
    for quantity, ratio in ratios.items():
        memory.record_calibration(scope, quantity, ratio)
