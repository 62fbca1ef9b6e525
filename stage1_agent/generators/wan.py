"""Wan 2.2 image-to-video through diffusers (`WanImageToVideoPipeline`), loaded by name."""

from __future__ import annotations

from typing import Any

import numpy as np

from stage1_agent.generators.diffusers_common import pick_device, pick_dtype, seeded
from stage1_agent.generators.frames import WAN_A14B, WAN_TI2V_5B, fit_image, normalise_frames, normalise_size, to_uint8_frames
from stage1_agent.records import Prompt, Task, Video


class WanGenerator:
    """Single-image generation: humanoid / wheeled first-person views (paper's routing).

    Defaults are the 5B TI2V model's: 121 frames at 24 fps, 704x1280, sizes in multiples of 32.
    For the A14B I2V model use num_frames=81, fps=16, spatial=16.
    """

    name = "wan2.2"

    def __init__(
        self,
        model_id: str = "Wan-AI/Wan2.2-TI2V-5B-Diffusers",
        num_frames: int = 121,
        fps: int = 24,
        height: int = 704,
        width: int = 1280,
        spatial: int | None = None,
        num_inference_steps: int = 50,
        guidance_scale: float = 5.0,
        device: str | None = None,
        dtype: str | None = None,
        max_sequence_length: int = 512,
        cpu_offload: bool = False,
    ) -> None:
        self.model_id = model_id
        rule = WAN_A14B if (spatial == 16 or (spatial is None and "A14B" in model_id)) else WAN_TI2V_5B
        self.num_frames = normalise_frames(num_frames, rule)
        self.height, self.width = normalise_size(height, width, rule)
        self.fps = fps
        self.steps, self.guidance = num_inference_steps, guidance_scale
        self.device = pick_device(device)
        self.dtype_name = dtype
        self.max_sequence_length = max_sequence_length
        self.cpu_offload = cpu_offload
        self._pipe: Any = None

    def supports(self, task: Task) -> bool:
        return task.image is not None

    def pipeline(self) -> Any:
        if self._pipe is None:
            from diffusers import WanImageToVideoPipeline

            pipe = WanImageToVideoPipeline.from_pretrained(self.model_id, torch_dtype=pick_dtype(self.dtype_name, self.device))
            if self.cpu_offload and self.device.startswith("cuda"):
                pipe.enable_model_cpu_offload()
            else:
                pipe.to(self.device)
            pipe.set_progress_bar_config(disable=True)
            self._pipe = pipe
        return self._pipe

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video:
        from PIL import Image

        if task.image is None:
            raise ValueError("wan2.2 image-to-video needs the first image")
        pipe = self.pipeline()
        first = Image.fromarray(fit_image(task.image, self.height, self.width))
        kwargs: dict[str, Any] = {}
        if task.goal_image is not None:
            import torch

            goal = fit_image(task.goal_image, self.height, self.width)
            kwargs["last_image"] = torch.from_numpy(goal).permute(2, 0, 1)[None].float() / 255.0
        out = pipe(
            image=first,
            prompt=prompt.full_text(),
            negative_prompt=prompt.negative or None,
            height=self.height,
            width=self.width,
            num_frames=self.num_frames,
            num_inference_steps=self.steps,
            guidance_scale=self.guidance,
            generator=seeded(self.device, seed),
            output_type="np",
            max_sequence_length=self.max_sequence_length,
            **kwargs,
        )
        frames = to_uint8_frames(out.frames)
        return Video(frames=frames, fps=self.fps, generator=self.name,
                     info={"kind": "diffusion", "model": self.model_id, "shape": list(np.shape(frames))})
