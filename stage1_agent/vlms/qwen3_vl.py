"""Prompt VLM run locally with transformers (default Qwen3-VL-8B-Instruct), loaded by name."""

from __future__ import annotations

from typing import Any

from stage1_agent.generators.diffusers_common import LocalVLModel
from stage1_agent.grounding import ground_missing_goal
from stage1_agent.intent import parse_instruction
from stage1_agent.memory import MemoryView
from stage1_agent.openai_client import ModelReplyError, correction
from stage1_agent.records import Prompt, Task
from stage1_agent.replies import parse_prompt_reply
from stage1_agent.vlms.motion_text import BASE_NEGATIVE, plan_from_intent
from stage1_agent.vlms.openai import prompt_request


class Qwen3VLPrompter(LocalVLModel):
    """Writes the generator prompt and motion plan from the instruction and I_0, retrying unparseable replies."""

    name = "qwen3-vl"
    model_class = "AutoModelForImageTextToText"

    def __init__(self, model_id: str = "Qwen/Qwen3-VL-8B-Instruct", device: str | None = None, dtype: str | None = None,
                 max_new_tokens: int = 600, retries: int = 2) -> None:
        super().__init__(model_id, device, dtype)
        self.max_new_tokens, self.retries = max_new_tokens, retries

    def reply(self, text: str, images: list[Any], follow_up: list[dict] = ()) -> str:
        """One greedy generation for a user turn of images followed by text (and `follow_up` turns after it)."""
        import torch
        from PIL import Image

        self._load()
        content = [{"type": "image"} for _ in images] + [{"type": "text", "text": text}]
        turns = [{"role": m["role"], "content": [{"type": "text", "text": m["content"]}]} for m in follow_up]
        chat_text = self._processor.apply_chat_template([{"role": "user", "content": content}, *turns],
                                                        add_generation_prompt=True, tokenize=False)
        inputs = self._processor(text=[chat_text], images=[Image.fromarray(i) for i in images] or None, return_tensors="pt")
        inputs = inputs.to(self._model.device)
        with torch.no_grad():
            out = self._model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False)
        return self._processor.batch_decode(out[:, inputs["input_ids"].shape[1]:], skip_special_tokens=True)[0]

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt:
        default = plan_from_intent(parse_instruction(task.instruction), task.embodiment)
        request = prompt_request(task, generator, memory)
        errors: list[str] = []
        follow_up: list[dict] = []
        for _ in range(self.retries + 1):
            reply = self.reply(request, [task.image] if task.image is not None else [], follow_up)
            try:
                text, negative, plan = parse_prompt_reply(reply, default)
            except ValueError as err:
                errors.append(str(err))
                follow_up += correction(reply, str(err))  # greedy decoding would repeat itself if asked again
                continue
            return Prompt(text=text, negative=negative or BASE_NEGATIVE, motion=ground_missing_goal(plan, task),
                          generator=generator)
        raise ModelReplyError(f"{self.model_id} gave no valid prompt JSON after {self.retries + 1} tries: {errors}")
