"""Orchestrator LLM on an OpenAI-compatible endpoint: it picks one refinement from the options the
rules allow (the catalogue filtered by short-term memory); its choice is validated, never executed."""

from __future__ import annotations

from stage1_agent.intent import parse_instruction
from stage1_agent.memory import MemoryView
from stage1_agent.openai_client import ModelReplyError, OpenAIEndpoint, chat, correction
from stage1_agent.orchestrators.candidates import allowed, switch_options
from stage1_agent.records import Evaluation, Prompt, Task
from stage1_agent.refinements import apply_refinement
from stage1_agent.replies import ORCHESTRATOR_REQUEST, parse_choice_reply


class OpenAIOrchestrator:
    name = "openai"

    def __init__(self, model: str | None = None, env_prefix: str = "ACTION_AGENT_OPENAI", retries: int = 2) -> None:
        self.endpoint = OpenAIEndpoint.from_env(env_prefix, model)
        self.retries = retries

    def refine(self, task: Task, prompt: Prompt, bottleneck: str, evaluation: Evaluation, memory: MemoryView,
               generators: tuple[str, ...]) -> tuple[Prompt, str] | None:
        intent = parse_instruction(task.instruction)
        lead = evaluation.critique.failure_modes[0] if evaluation.critique.failure_modes else None
        options = [r.key for r in allowed(task, prompt, bottleneck, memory, intent, lead)] + switch_options(prompt, memory, generators)
        if not options:
            return None
        scores = evaluation.scores.as_dict() if evaluation.scores else {}
        text = ORCHESTRATOR_REQUEST.format(
            rules=memory.rules, instruction=task.instruction, embodiment=task.embodiment, scores=scores, bottleneck=bottleneck,
            modes=evaluation.critique.failure_modes, notes=evaluation.critique.notes, tried=sorted(memory.short_term.tried()),
            options=options)
        messages: list[dict] = [{"role": "user", "content": text}]
        errors = []
        for _ in range(self.retries + 1):
            reply = chat(self.endpoint, messages, max_tokens=200)
            try:
                key = parse_choice_reply(reply, options)
            except ValueError as err:
                errors.append(str(err))
                messages += correction(reply, str(err))
                continue
            return apply_refinement(prompt, key, intent), key
        raise ModelReplyError(f"orchestrator gave no valid choice after {self.retries + 1} tries: {errors}")
