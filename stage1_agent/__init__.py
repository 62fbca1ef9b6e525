"""Stage I of Action Agent: the agentic loop that imagines and validates a reference video."""

from stage1_agent.config import Stage1Config
from stage1_agent.loop import ImaginationLoop, LoopConfig
from stage1_agent.memory import LongTermMemory, ShortTermMemory, load_rules
from stage1_agent.protocols import Evaluator, Orchestrator, PromptVLM, VideoGenerator
from stage1_agent.records import Evaluation, LoopResult, MotionPlan, Prompt, Scores, Task, Video

__all__ = [
    "Evaluation", "Evaluator", "ImaginationLoop", "LongTermMemory", "LoopConfig", "LoopResult", "MotionPlan", "Orchestrator",
    "Prompt", "PromptVLM", "Scores", "ShortTermMemory", "Stage1Config", "Task", "Video", "VideoGenerator", "load_rules",
]
