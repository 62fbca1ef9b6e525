"""Step 2 of Algorithm 1: pick the generator from embodiment, inputs and long-term memory."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from stage1_agent.memory import LongTermMemory
from stage1_agent.protocols import VideoGenerator
from stage1_agent.records import Task

# Preference order per input situation. Single-image diffusion suits humanoid / wheeled head-camera
# views; keyframe interpolation suits drones (large viewpoint change) or any task with a goal image.
SIM = ("sim", "sim-oracle", "sim-oracle-goal")  # rehearsals (the oracle ones for comparison runs only)
SINGLE_IMAGE_ORDER = (*SIM, "wan2.2", "ltx", "egomotion")
KEYFRAME_ORDER = (*SIM, "ltx", "wan2.2", "egomotion")
MIN_EVIDENCE = 3  # attempts before memory may override the rule-based choice


def route(task: Task, generators: Mapping[str, VideoGenerator], memory: LongTermMemory | None) -> str:
    """Name of the generator to start with; only generators that support the task are considered."""
    usable = [name for name, gen in generators.items() if gen.supports(task)]
    if not usable:
        raise RuntimeError(f"no configured generator supports task {task.task_id} (have {sorted(generators)})")
    order: Sequence[str] = KEYFRAME_ORDER if (task.goal_image is not None or task.embodiment == "drone") else SINGLE_IMAGE_ORDER
    ranked = sorted(usable, key=lambda n: order.index(n) if n in order else len(order))
    choice = ranked[0]
    if memory is not None:
        stats = memory.generator_stats(task.embodiment)
        rate = {n: stats[n][0] / stats[n][1] for n in usable if n in stats and stats[n][1] >= MIN_EVIDENCE}
        if rate:
            best = max(rate, key=lambda n: (rate[n], -ranked.index(n)))
            if best != choice and rate[best] > rate.get(choice, 0.0):
                choice = best
    return choice
