"""The four roles of the loop as structural interfaces; a backend is anything with these methods."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from stage1_agent.memory import MemoryView
from stage1_agent.records import Evaluation, Prompt, Task, Video


@runtime_checkable
class VideoGenerator(Protocol):
    """Turns (first image, prompt) into a candidate clip."""

    name: str

    def supports(self, task: Task) -> bool:
        """Whether this generator can serve the task at all (e.g. `sim` needs a sim task)."""
        ...

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video: ...


@runtime_checkable
class PromptVLM(Protocol):
    """Writes the enhanced ego-motion prompt for a task (first attempt of the loop)."""

    name: str

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt: ...


@runtime_checkable
class Evaluator(Protocol):
    """Scores a clip against the instruction: PA, PP, VQ in 0..100 plus a structured critique."""

    name: str

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation: ...


@runtime_checkable
class Orchestrator(Protocol):
    """Chooses the next refinement for the bottleneck score, never one short-term memory marks failed."""

    name: str

    def refine(
        self,
        task: Task,
        prompt: Prompt,
        bottleneck: str,
        evaluation: Evaluation,
        memory: MemoryView,
        generators: tuple[str, ...],
    ) -> tuple[Prompt, str] | None:
        """Return (refined prompt, refinement key), or None when nothing untried is left."""
        ...
