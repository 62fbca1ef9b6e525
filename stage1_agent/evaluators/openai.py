"""Judge served by any OpenAI-compatible endpoint: sampled frames + our rubric, tolerant parsing."""

from __future__ import annotations

from stage1_agent.evaluators.frames_sample import sample_frames
from stage1_agent.openai_client import ModelReplyError, OpenAIEndpoint, chat, image_part
from stage1_agent.records import Critique, Evaluation, Prompt, Task, Video
from stage1_agent.replies import FAILURE_MODES, RUBRIC, parse_judge_reply


class OpenAIEvaluator:
    name = "openai"

    def __init__(self, model: str | None = None, env_prefix: str = "ACTION_AGENT_OPENAI", frames: int = 8, max_tokens: int = 900) -> None:
        self.endpoint = OpenAIEndpoint.from_env(env_prefix, model)
        self.frames, self.max_tokens = frames, max_tokens

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        text = RUBRIC.format(instruction=task.instruction, embodiment=task.embodiment, modes=", ".join(FAILURE_MODES))
        content = [{"type": "text", "text": text}] + [image_part(f, 384) for f in sample_frames(video.frames, self.frames)]
        try:
            reply = chat(self.endpoint, [{"role": "user", "content": content}], max_tokens=self.max_tokens)
        except ModelReplyError as err:
            return Evaluation(scores=None, critique=Critique(["evaluator_missing"], str(err)))
        return parse_judge_reply(reply)
