"""Deterministic orchestrator that follows rules.md: bottleneck first, named failure modes first,
long-term winners next, never a refinement short-term memory saw fail, generator switch last."""

from __future__ import annotations

from stage1_agent.intent import parse_instruction
from stage1_agent.memory import MemoryView
from stage1_agent.orchestrators.candidates import allowed, switch_options
from stage1_agent.records import Evaluation, Prompt, Task
from stage1_agent.refinements import apply_refinement, strategy_group


class RuleOrchestrator:
    name = "rule"

    def refine(self, task: Task, prompt: Prompt, bottleneck: str, evaluation: Evaluation, memory: MemoryView,
               generators: tuple[str, ...]) -> tuple[Prompt, str] | None:
        intent = parse_instruction(task.instruction)
        modes = set(evaluation.critique.failure_modes)
        kind = task.category or intent.kind
        pooled: dict[str, tuple[int, int]] = {}
        for k, w, t in memory.long_term.strategies(task.embodiment, kind, prompt.generator):
            pw, pt = pooled.get(strategy_group(k), (0, 0))
            pooled[strategy_group(k)] = (pw + w, pt + t)
        wins = {k: (w / max(t, 1), w) for k, (w, t) in pooled.items()}
        lead = evaluation.critique.failure_modes[0] if evaluation.critique.failure_modes else None
        candidates = allowed(task, prompt, bottleneck, memory, intent, lead)
        addressed = [r for r in candidates if modes.intersection(r.modes)]
        if addressed:
            # Among edits that name an observed failure mode, prefer what memory says rescued similar tasks.
            ranked = sorted(addressed, key=lambda r: (-wins.get(strategy_group(r.key), (0.0, 0))[0], addressed.index(r)))
            key = ranked[0].key
        else:
            switches = switch_options(prompt, memory, generators)
            generic = [r for r in candidates if r.key in ("reseed",) or not r.modes]
            if switches:
                key = switches[0]
            elif generic:
                key = generic[0].key
            elif candidates:
                key = candidates[0].key
            else:
                return None
        return apply_refinement(prompt, key, intent, evaluation.critique.measurements), key
