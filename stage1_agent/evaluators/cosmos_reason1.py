"""Cosmos-Reason1 judge through transformers. The checkpoint is a Qwen2.5-VL model, so it loads with
the Qwen2.5-VL classes (no remote code); it answers `<think>..</think><answer>..</answer>`, and the
rubric prompt and the tolerant parser are ours."""

from __future__ import annotations

from stage1_agent.evaluators.frames_sample import sample_frames
from stage1_agent.generators.diffusers_common import LocalVLModel
from stage1_agent.records import Evaluation, Prompt, Task, Video
from stage1_agent.replies import FAILURE_MODES, RUBRIC, parse_judge_reply


class CosmosReason1Evaluator(LocalVLModel):
    """Judges a clip from `frames` evenly sampled frames, at their real rate, against the rubric."""

    name = "cosmos-reason1"
    model_class = "Qwen2_5_VLForConditionalGeneration"

    def __init__(self, model_id: str = "nvidia/Cosmos-Reason1-7B", device: str | None = None, dtype: str | None = None,
                 frames: int = 16,  # sampled evenly from the clip; the processor is told their real rate
                 max_new_tokens: int = 1024) -> None:  # room for the reasoning before the verdict
        super().__init__(model_id, device, dtype)
        self.frames = frames
        self.max_new_tokens = max_new_tokens

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        import numpy as np
        import torch

        self._load()
        text = RUBRIC.format(instruction=task.instruction, embodiment=task.embodiment, modes=", ".join(FAILURE_MODES))
        messages = [{"role": "user", "content": [{"type": "video"}, {"type": "text", "text": text}]}]
        chat_text = self._processor.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
        clip = np.stack(sample_frames(video.frames, self.frames))
        # The sampled frames' own rate, so the model's temporal positions match the clip's real timing.
        fps = float(video.fps) * len(clip) / max(len(video.frames), 1)
        inputs = self._processor(text=[chat_text], videos=[clip], return_tensors="pt", do_sample_frames=False,
                                 video_metadata=[{"fps": fps, "total_num_frames": len(clip)}]).to(self._model.device)
        with torch.no_grad():
            out = self._model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False)
        reply = self._processor.batch_decode(out[:, inputs["input_ids"].shape[1]:], skip_special_tokens=True)[0]
        return parse_judge_reply(reply)
