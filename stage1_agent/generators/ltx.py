"""LTX-Video through diffusers' `LTXConditionPipeline`: first-frame conditioning, plus the goal image
as a last-frame keyframe when one is given (keyframe interpolation, used for drones).

Keyframe conditioning needs LTX-Video 0.9.5 or later, hence the default checkpoint. The pipeline passes
its own sigma schedule, so a scheduler saved with dynamic shifting on (as 0.9.0 / 0.9.1 ship it, which makes
the pipeline fail with "mu must be passed") is rebuilt with it off, and the log says so.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from stage1_agent.generators.diffusers_common import pick_device, pick_dtype, seeded
from stage1_agent.generators.frames import LTX, fit_image, normalise_frames, normalise_size, to_uint8_frames
from stage1_agent.records import Prompt, Task, Video
from stage1_agent.residency import move_module

log = logging.getLogger(__name__)


class LTXGenerator:
    name = "ltx"

    def __init__(
        self,
        model_id: str = "Lightricks/LTX-Video-0.9.5",
        num_frames: int = 121,
        fps: int = 24,
        height: int = 512,
        width: int = 704,
        num_inference_steps: int = 40,
        guidance_scale: float = 3.0,
        device: str | None = None,
        dtype: str | None = None,
        max_sequence_length: int = 256,
        decode_timestep: float = 0.0,  # decode noise for timestep-conditioned VAEs (0.9.1+ cards use ~0.03-0.05)
        image_cond_noise_scale: float = 0.15,  # noise on the conditioning frames (the pipeline's default)
        vae_tiling: bool = True,  # decode in tiles: far less peak memory at 704x512x121
    ) -> None:
        self.model_id = model_id
        self.num_frames = normalise_frames(num_frames, LTX)
        self.height, self.width = normalise_size(height, width, LTX)
        self.fps = fps
        self.steps, self.guidance = num_inference_steps, guidance_scale
        self.device = pick_device(device)
        self.dtype_name = dtype
        self.max_sequence_length = max_sequence_length
        self.decode_timestep, self.image_cond_noise_scale = decode_timestep, image_cond_noise_scale
        self.vae_tiling = vae_tiling
        self._pipe: Any = None

    def supports(self, task: Task) -> bool:
        return task.image is not None

    def pipeline(self) -> Any:
        if self._pipe is None:
            from diffusers import LTXConditionPipeline

            pipe = LTXConditionPipeline.from_pretrained(self.model_id, torch_dtype=pick_dtype(self.dtype_name, self.device))
            pipe.scheduler = static_shift_scheduler(pipe.scheduler)
            if self.vae_tiling:
                pipe.vae.enable_tiling()
            pipe.to(self.device)
            pipe.set_progress_bar_config(disable=True)
            self._pipe = pipe
        elif not getattr(self, "cpu_offload", False):
            move_module(self._pipe, self.device)
        return self._pipe

    def to_host(self) -> None:
        """Weights to host memory while another model runs (see `residency`)."""
        if self._pipe is not None and not getattr(self, "cpu_offload", False):
            move_module(self._pipe, "cpu")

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
            decode_timestep=self.decode_timestep,
            image_cond_noise_scale=self.image_cond_noise_scale,
        )
        frames = to_uint8_frames(out.frames)
        return Video(frames=frames, fps=self.fps, generator=self.name,
                     info={"kind": "diffusion", "model": self.model_id, "keyframes": len(conditions),
                           "conditioned_on": ["first_image", *(["goal_image"] if task.goal_image is not None else [])],
                           "shape": list(np.shape(frames))})


def static_shift_scheduler(scheduler: Any) -> Any:
    """The scheduler with dynamic shifting off: `LTXConditionPipeline` sets explicit timesteps and passes no
    `mu`, so a dynamic-shifting config (LTX-Video 0.9.0 / 0.9.1) would make every call fail."""
    if not scheduler.config.get("use_dynamic_shifting", False):
        return scheduler
    log.warning("LTX scheduler saved with use_dynamic_shifting=true (LTX-Video < 0.9.5): turned off, as "
                "LTXConditionPipeline computes its own schedule; keyframes need LTX-Video 0.9.5+")
    return type(scheduler).from_config(scheduler.config, use_dynamic_shifting=False)
