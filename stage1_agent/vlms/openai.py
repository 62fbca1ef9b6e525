"""Prompt VLM served by any OpenAI-compatible endpoint (first image + rules + memory in, JSON out)."""

from __future__ import annotations

import logging

from stage1_agent.grounding import ground_missing_goal
from stage1_agent.intent import parse_instruction
from stage1_agent.memory import MemoryView
from stage1_agent.openai_client import ModelReplyError, OpenAIEndpoint, chat, correction, image_part
from stage1_agent.records import Prompt, Task
from stage1_agent.replies import PROMPT_REQUEST, parse_prompt_reply
from stage1_agent.vlms.motion_text import BASE_NEGATIVE, plan_from_intent

log = logging.getLogger(__name__)


def prompt_request(task: Task, generator: str, memory: MemoryView) -> str:
    negatives = ", ".join([BASE_NEGATIVE, *memory.long_term.negatives(task.embodiment)[:4]])
    return PROMPT_REQUEST.format(rules=memory.rules, embodiment=task.embodiment, instruction=task.instruction,
                                 generator=generator, negatives=negatives)


class OpenAIPrompter:
    name = "openai"

    def __init__(self, model: str | None = None, env_prefix: str = "ACTION_AGENT_OPENAI", retries: int = 2,
                 max_tokens: int = 700) -> None:
        self.endpoint = OpenAIEndpoint.from_env(env_prefix, model)
        self.retries, self.max_tokens = retries, max_tokens

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt:
        default = plan_from_intent(parse_instruction(task.instruction), task.embodiment)
        content = [{"type": "text", "text": prompt_request(task, generator, memory)}]
        if task.image is not None:
            content.append(image_part(task.image))
        messages: list[dict] = [{"role": "user", "content": content}]
        errors = []
        for _ in range(self.retries + 1):
            reply = chat(self.endpoint, messages, max_tokens=self.max_tokens)
            try:
                text, negative, plan = parse_prompt_reply(reply, default)
            except ValueError as err:
                errors.append(str(err))
                messages += correction(reply, str(err))  # the next try is told what was wrong, not asked again
                continue
            return Prompt(text=text, negative=negative or BASE_NEGATIVE, motion=ground_missing_goal(plan, task),
                          generator=generator)
        raise ModelReplyError(f"prompt VLM gave no valid JSON after {self.retries + 1} tries: {errors}")
