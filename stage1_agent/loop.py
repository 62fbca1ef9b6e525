"""Algorithm 1: route, prompt, generate, evaluate, accept or refine the bottleneck, at most K_max times."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace

from stage1_agent.intent import parse_instruction
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermEntry, ShortTermMemory, load_rules
from stage1_agent.priming import (PrimingPolicy, calibrate_from_memory, calibration_scope, dead_end, prime_from_memory,
                                  state_scopes, task_states)
from stage1_agent.orchestrators.candidates import remeasured
from stage1_agent.protocols import Evaluator, Orchestrator, PromptVLM, VideoGenerator
from stage1_agent.records import Critique, Evaluation, GenerationFailed, IterationRecord, LoopResult, Prompt, Task
from stage1_agent.refinements import BY_KEY, SWITCH_PREFIX, apply_refinement
from stage1_agent.residency import release_others
from stage1_agent.routing import route
from stage1_agent.veto import DEFAULT_MARGIN_M, accepts, apply_veto

log = logging.getLogger(__name__)
FACT_KEYS = ("collided", "reached_goal", "success", "min_clearance", "conditioned_on")
NOT_UNDERSTOOD = "instruction_not_understood"  # the failure mode of a task whose instruction no rule reads
DROP_MEMORY = "drop_memory"  # the step back from memory's first attempt to the plain one


@dataclass(frozen=True)
class LoopConfig:
    tau: float = 80.0  # accept when mean(PA, PP, VQ) >= tau
    k_max: int = 5
    seed: int = 0
    use_long_term_memory: bool = True  # False = every task starts from an empty memory
    evaluator_retries: int = 2  # extra evaluations when the judge's reply does not parse
    max_primed_edits: int = 3  # long-term strategies applied up-front to the first attempt
    veto_clearance_m: float = DEFAULT_MARGIN_M  # rehearsal clearance below this (or a collision) blocks acceptance

    @property
    def priming(self) -> PrimingPolicy:
        return PrimingPolicy(limit=self.max_primed_edits)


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

    def _evaluate(self, task: Task, video, prompt: Prompt) -> Evaluation:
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
        cfg = self.config
        long_term = self.long_term if cfg.use_long_term_memory else LongTermMemory(None)
        memory = MemoryView(rules=self.rules, long_term=long_term, short_term=ShortTermMemory())
        intent = parse_instruction(task.instruction)
        readers = [c.name for c in (self.vlm, self.evaluator) if getattr(c, "rule_based", False)]
        if not intent.understood and readers:
            why = (f"{NOT_UNDERSTOOD}: the offline parser used by {' and '.join(readers)} reads English motion instructions "
                   f"and found none in {task.instruction!r}; rephrase it, or use a VLM prompter and judge")
            log.warning("%s: %s", task.task_id, why)
            return LoopResult(task.task_id, False, None, None, None, [], stopped=why)
        usable = tuple(n for n, g in self.generators.items() if g.supports(task))
        generator = route(task, self.generators, long_term if cfg.use_long_term_memory else None)
        release_others(self.vlm, self.components)  # one large model on the accelerator at a time
        prompt = replace(self.vlm.build_prompt(task, generator, memory), generator=generator)
        estimate = prompt.motion  # the first estimate from I_0, before memory corrects it
        primed: tuple[str, ...] = ()
        fallback = None  # the first attempt without memory's primed edits, tried when the primed one fails
        if cfg.use_long_term_memory:
            # A wrong calibration shows up as a measured route-size miss that the judge's correction fixes;
            # a primed edit that does not fit this task has no such correction, hence the fallback.
            prompt = calibrate_from_memory(prompt, task, long_term, cfg.priming)
            unprimed = prompt
            prompt, primed = prime_from_memory(prompt, task, long_term, cfg.priming)
            fallback = unprimed if primed else None

        records: list[IterationRecord] = []
        best: tuple[float, int, Prompt, Evaluation] | None = None
        best_video = None
        passed = False
        kind = task.category or intent.kind
        states: list[str] = []  # where the task stood after each rejected refinement (`task_states`)
        stopped = ""
        for iteration in range(1, cfg.k_max + 1):
            start = time.perf_counter()
            gen = self.generators[prompt.generator]
            release_others(gen, self.components)
            try:
                video = gen.generate(task, prompt, seed=cfg.seed + prompt.motion.seed)
            except GenerationFailed as err:  # no clip: the attempt fails with its named mode, and so does the task
                records.append(IterationRecord(iteration, prompt, prompt.generator, None, Critique([err.mode], str(err)),
                                               None, None, time.perf_counter() - start, False, {}))
                stopped = str(err)
                log.warning("%s: %s", task.task_id, err)
                break
            # The rehearsal's physics facts veto unsafe clips, unless the judge is held to pixels only.
            facts_for_veto = video.info if getattr(self.evaluator, "use_sim_facts", True) else {}
            ev = apply_veto(self._evaluate(task, video, prompt), facts_for_veto, cfg.veto_clearance_m)
            facts = {k: video.info[k] for k in FACT_KEYS if k in video.info}
            record = IterationRecord(iteration, prompt, prompt.generator, ev.scores, ev.critique, None, None, 0.0, False, facts)
            records.append(record)
            if ev.scores is None:
                # A missing verdict is never turned into a score; move on with a new seed.
                record.critique = Critique(["evaluator_missing"], ev.critique.notes)
                prompt = apply_refinement(prompt, "reseed", intent)
                record.refinement = "reseed"
                record.seconds = time.perf_counter() - start
                continue
            memory.short_term.resolve_last(ev.scores.as_dict(), tuple(ev.critique.failure_modes))
            rank = (not ev.critique.blocking, ev.scores.mean)  # a vetoed clip never outranks a safe one
            if best is None or rank > best[0]:
                best, best_video = (rank, iteration, prompt, ev), video
            if accepts(ev, cfg.tau):
                record.accepted = passed = True
                record.seconds = time.perf_counter() - start
                break
            # Bottleneck-first greedy step from the best prompt so far (a failed edit is rolled back).
            _, _, base_prompt, base_ev = best
            assert base_ev.scores is not None
            bottleneck = base_ev.scores.lowest()
            record.bottleneck = bottleneck
            if iteration == 1 and fallback is not None and iteration < cfg.k_max:
                # Memory primed this first attempt with edits from other tasks and it was rejected: they may
                # not fit this one, so the next attempt goes without them (never more than this one iteration
                # behind the unprimed loop); the better of the two is refined after.
                prompt, record.refinement = fallback, DROP_MEMORY
                record.seconds = time.perf_counter() - start
                continue
            dropped = int(len(records) > 1 and records[0].refinement == DROP_MEMORY)  # not a step of this task's own search
            if iteration - dropped > 1 and iteration < cfg.k_max:
                now = task_states(iteration - dropped, _lead(base_ev))
                states += now
                why = next((w for st in now if (w := dead_end(long_term, task.embodiment, kind, estimate.grounding_method,
                                                               st, cfg.priming))), None) if cfg.use_long_term_memory else None
                if why:
                    stopped = f"memory: {why}"
                    record.seconds = time.perf_counter() - start
                    log.info("%s: stopping after iteration %d (%s)", task.task_id, iteration, stopped)
                    break
            if iteration < cfg.k_max:
                step = None
                if best[1] != iteration:
                    # The latest clip came out worse than the best and is rolled back, but a measurement it
                    # carries (the landmark seen from its viewpoint) still sizes the next measured edit.
                    step = remeasured(task, base_prompt, bottleneck, ev, memory, intent,
                                      [r.prompt.motion for r in records], _lead(base_ev), prompt)
                if step is None:
                    step = self.orchestrator.refine(task, base_prompt, bottleneck, base_ev, memory, usable)
                if step is None:
                    record.seconds = time.perf_counter() - start
                    stopped = "no untried refinement left"
                    log.info("%s: no untried refinement left after iteration %d", task.task_id, iteration)
                    break
                prompt, key = step
                record.refinement = key
                addressed = tuple(m for m in base_ev.critique.failure_modes if key in BY_KEY and m in BY_KEY[key].modes)
                lead = _lead(base_ev) or ""
                memory.short_term.add(ShortTermEntry(iteration, key, bottleneck, float(base_ev.scores.as_dict()[bottleneck]),
                                                     modes=addressed, lead_mode=lead))
            record.seconds = time.perf_counter() - start

        result = LoopResult(
            task_id=task.task_id,
            passed=passed,
            best_video=best_video,
            best_scores=None if best is None else best[3].scores,
            best_iteration=None if best is None else best[1],
            iterations=records,
            stopped=stopped,
        )
        final_prompt = best[2] if best is not None else prompt
        long_term.record_task(
            embodiment=task.embodiment,
            kind=kind,
            generator=final_prompt.generator,
            passed=passed,
            # Strategies are what this task's own refinements found; primed edits are scored by `primed` only
            # (crediting them as strategies whenever the task passed anyway would make priming feed itself).
            accepted_edits=tuple(e for e in _own_edits(final_prompt.edits, primed) if not e.startswith(SWITCH_PREFIX)),
            tried_edits=tuple(sorted(memory.short_term.tried())),
            negative=final_prompt.negative,
            # Only modes that cost a first attempt are worth pre-empting on later tasks.
            first_modes=tuple(records[0].critique.failure_modes) if records and records[0].scores is not None
            and not records[0].accepted else (),
            fix_outcomes=memory.short_term.fix_outcomes(),
            primed_edits=primed,
            first_accepted=bool(records and records[0].accepted),
            edit_outcomes=memory.short_term.edit_outcomes(),
            states=tuple(states),
            state_scopes=state_scopes(task.embodiment, kind, estimate.grounding_method),
        )
        if passed:
            _record_calibration(long_term, task, kind, estimate, final_prompt.motion)
        if flush:
            long_term.flush()
        return result

    def flush(self) -> None:
        """Write what the tasks run so far taught the long-term memory into its file."""
        if self.config.use_long_term_memory:
            self.long_term.flush()


def _own_edits(edits: tuple[str, ...], primed: tuple[str, ...]) -> tuple[str, ...]:
    """The edits this task's refinements made (a prompt that kept memory's primed edits starts with them)."""
    return edits[len(primed):] if primed and edits[:len(primed)] == primed else edits


def _lead(ev: Evaluation) -> str | None:
    return ev.critique.failure_modes[0] if ev.critique.failure_modes else None


def _record_calibration(memory: LongTermMemory, task: Task, kind: str, first, final) -> None:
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
    for quantity, ratio in ratios.items():
        memory.record_calibration(calibration_scope(task.embodiment, kind, first.grounding_method), quantity, ratio)
