"""Offline prompt writer: motion plan from the parsed instruction, wording from the plan, negatives from memory."""

from __future__ import annotations

from stage1_agent.grounding import ground_plan
from stage1_agent.intent import parse_instruction
from stage1_agent.memory import MemoryView
from stage1_agent.records import Prompt, Task
from stage1_agent.tasks import first_depth, first_image
from stage1_agent.vlms.motion_text import BASE_NEGATIVE, describe, plan_from_intent


class TemplatePrompter:
    name = "template"
    rule_based = True  # reads the instruction with `parse_instruction`

    def __init__(self, max_memory_negatives: int = 4, ground: bool = True) -> None:
        self.max_memory_negatives = max_memory_negatives
        self.ground = ground  # estimate the route's geometry from I_0 (a VLM looking at the image)

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt:
        intent = parse_instruction(task.instruction)
        plan = plan_from_intent(intent, task.embodiment)
        if self.ground:
            plan = ground_plan(plan, intent, task, first_image(task), first_depth(task))
        negatives = [BASE_NEGATIVE, *memory.long_term.negatives(task.embodiment)[: self.max_memory_negatives]]
        seen: list[str] = []
        for phrase in ", ".join(negatives).split(","):
            if phrase.strip() and phrase.strip() not in seen:
                seen.append(phrase.strip())
        return Prompt(text=describe(plan, task.embodiment), negative=", ".join(seen), motion=plan, generator=generator)
