"""LTX-Video through diffusers' `LTXConditionPipeline`: first-frame conditioning, plus the goal image
as a last-frame keyframe when one is given (keyframe interpolation, used for drones).

Keyframe conditioning needs LTX-Video 0.9.5 or later, hence the default checkpoint. The pipeline passes
its own sigma schedule, so a scheduler saved with dynamic shifting on (as 0.9.0 / 0.9.1 ship it, which makes
the pipeline fail with "mu must be passed") is rebuilt with it off, and the log says so.
"""

from __future__ import annotations

import logging
from typing import Any

from stage1_agent.generators.diffusers_common import DiffusersVideoGenerator, pick_dtype
from stage1_agent.generators.frames import LTX, fit_image, normalise_frames, normalise_size
from stage1_agent.records import Prompt, Task, Video

log = logging.getLogger(__name__)


class LTXGenerator(DiffusersVideoGenerator):
    name = "ltx"

    def __init__(self, model_id: str = "Lightricks/LTX-Video-0.9.5", num_frames: int = 121, fps: int = 24,
                 height: int = 512, width: int = 704, num_inference_steps: int = 40, guidance_scale: float = 3.0,
                 device: str | None = None, dtype: str | None = None, max_sequence_length: int = 256,
                 decode_timestep: float = 0.0,  # decode noise for timestep-conditioned VAEs (0.9.1+ cards: 0.03-0.05)
                 image_cond_noise_scale: float = 0.15,  # noise on the conditioning frames (the pipeline's default)
                 vae_tiling: bool = True) -> None:  # decode in tiles: far less peak memory at 704x512x121
        height, width = normalise_size(height, width, LTX)
        super().__init__(model_id, num_frames=normalise_frames(num_frames, LTX), fps=fps, height=height, width=width,
                         num_inference_steps=num_inference_steps, guidance_scale=guidance_scale, device=device,
                         dtype=dtype, max_sequence_length=max_sequence_length, vae_tiling=vae_tiling)
        self.decode_timestep, self.image_cond_noise_scale = decode_timestep, image_cond_noise_scale

    def supports(self, task: Task) -> bool:
        return task.image is not None

    def load_pipeline(self) -> Any:
        from diffusers import LTXConditionPipeline

        pipe = LTXConditionPipeline.from_pretrained(self.model_id, torch_dtype=pick_dtype(self.dtype_name, self.device))
        pipe.scheduler = static_shift_scheduler(pipe.scheduler)
        return pipe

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
        out = pipe(conditions=conditions, frame_rate=self.fps, decode_timestep=self.decode_timestep,
                   image_cond_noise_scale=self.image_cond_noise_scale, **self.call_args(prompt, seed))
        conditioned = ["first_image", *(["goal_image"] if task.goal_image is not None else [])]
        return self.video(out.frames, conditioned, keyframes=len(conditions))


def static_shift_scheduler(scheduler: Any) -> Any:
    """The scheduler with dynamic shifting off: `LTXConditionPipeline` sets explicit timesteps and passes no
    `mu`, so a dynamic-shifting config (LTX-Video 0.9.0 / 0.9.1) would make every call fail."""
    if not scheduler.config.get("use_dynamic_shifting", False):
        return scheduler
    log.warning("LTX scheduler saved with use_dynamic_shifting=true (LTX-Video < 0.9.5): turned off, as "
                "LTXConditionPipeline computes its own schedule; keyframes need LTX-Video 0.9.5+")
    return type(scheduler).from_config(scheduler.config, use_dynamic_shifting=False)
