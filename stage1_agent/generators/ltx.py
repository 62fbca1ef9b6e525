"""LTX-Video through diffusers' `LTXConditionPipeline`: first-frame conditioning, plus the goal image
as a last-frame keyframe when one is given (keyframe interpolation, used for drones)."""

from __future__ import annotations

from typing import Any

import numpy as np

from stage1_agent.generators.diffusers_common import pick_device, pick_dtype, seeded
from stage1_agent.generators.frames import LTX, fit_image, normalise_frames, normalise_size, to_uint8_frames
from stage1_agent.records import Prompt, Task, Video


class LTXGenerator:
    name = "ltx"

    def __init__(
        self,
        model_id: str = "Lightricks/LTX-Video",
        num_frames: int = 121,
        fps: int = 24,
        height: int = 512,
        width: int = 704,
        num_inference_steps: int = 40,
        guidance_scale: float = 3.0,
        device: str | None = None,
        dtype: str | None = None,
        max_sequence_length: int = 256,
    ) -> None:
        self.model_id = model_id
        self.num_frames = normalise_frames(num_frames, LTX)
        self.height, self.width = normalise_size(height, width, LTX)
        self.fps = fps
        self.steps, self.guidance = num_inference_steps, guidance_scale
        self.device = pick_device(device)
        self.dtype_name = dtype
        self.max_sequence_length = max_sequence_length
        self._pipe: Any = None

    def supports(self, task: Task) -> bool:
        return task.image is not None

    def pipeline(self) -> Any:
        if self._pipe is None:
            from diffusers import LTXConditionPipeline

            pipe = LTXConditionPipeline.from_pretrained(self.model_id, torch_dtype=pick_dtype(self.dtype_name, self.device))
            pipe.to(self.device)
            pipe.set_progress_bar_config(disable=True)
            self._pipe = pipe
        return self._pipe

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video:
        from diffusers.pipelines.ltx.pipeline_ltx_condition import LTXVideoCondition
        from PIL import Image

        if task.image is None:
            raise ValueError("ltx needs the first image")
        pipe = self.pipeline()
        conditions = [LTXVideoCondition(image=Image.fromarray(fit_image(task.image, self.height, self.width)), frame_index=0)]
        if task.goal_image is not None:
            goal = Image.fromarray(fit_image(task.goal_image, self.height, self.width))
            conditions.append(LTXVideoCondition(image=goal, frame_index=self.num_frames - 1))
        out = pipe(
            conditions=conditions,
            prompt=prompt.full_text(),
            negative_prompt=prompt.negative or None,
            height=self.height,
            width=self.width,
            num_frames=self.num_frames,
            frame_rate=self.fps,
            num_inference_steps=self.steps,
            guidance_scale=self.guidance,
            generator=seeded(self.device, seed),
            output_type="np",
            max_sequence_length=self.max_sequence_length,
        )
        frames = to_uint8_frames(out.frames)
        return Video(frames=frames, fps=self.fps, generator=self.name,
                     info={"kind": "diffusion", "model": self.model_id, "keyframes": len(conditions),
                           "shape": list(np.shape(frames))})
