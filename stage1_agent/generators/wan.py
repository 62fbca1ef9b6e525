"""Wan 2.2 image-to-video through diffusers (`WanImageToVideoPipeline`), loaded by name."""

from __future__ import annotations

from typing import Any

from stage1_agent.generators.diffusers_common import DiffusersVideoGenerator, pick_dtype
from stage1_agent.generators.frames import WAN_A14B, WAN_TI2V_5B, fit_image, normalise_frames, normalise_size
from stage1_agent.records import Prompt, Task, Video


class WanGenerator(DiffusersVideoGenerator):
    """Single-image generation: humanoid / wheeled first-person views (paper's routing).

    Defaults are the 5B TI2V model's: 121 frames at 24 fps, 704x1280, sizes in multiples of 32.
    For the A14B I2V model use num_frames=81, fps=16, spatial=16 (and `guidance_scale_2` for its
    low-noise expert). A pipeline with `expand_timesteps` (TI2V-5B) conditions on the first frame only and
    would drop a goal image without a word, so goal-image tasks are not routed to it (`supports`).
    """

    name = "wan2.2"

    def __init__(self, model_id: str = "Wan-AI/Wan2.2-TI2V-5B-Diffusers", num_frames: int = 121, fps: int = 24,
                 height: int = 704, width: int = 1280, spatial: int | None = None, num_inference_steps: int = 50,
                 guidance_scale: float = 5.0, device: str | None = None, dtype: str | None = None,
                 max_sequence_length: int = 512, cpu_offload: bool = False,
                 guidance_scale_2: float | None = None,  # A14B: the low-noise expert's guidance (None: as guidance_scale)
                 vae_dtype: str | None = "float32",  # the model cards keep the Wan VAE in float32
                 vae_tiling: bool = True) -> None:
        rule = WAN_A14B if (spatial == 16 or (spatial is None and "A14B" in model_id)) else WAN_TI2V_5B
        height, width = normalise_size(height, width, rule)
        super().__init__(model_id, num_frames=normalise_frames(num_frames, rule), fps=fps, height=height,
                         width=width, num_inference_steps=num_inference_steps, guidance_scale=guidance_scale,
                         device=device, dtype=dtype, max_sequence_length=max_sequence_length, vae_tiling=vae_tiling,
                         cpu_offload=cpu_offload)
        self.guidance_2, self.vae_dtype = guidance_scale_2, vae_dtype
        # TI2V-5B checkpoints set expand_timesteps, where last_image is ignored; read from the loaded pipeline.
        self.first_frame_only = "TI2V" in model_id

    def supports(self, task: Task) -> bool:
        """A first image is needed; a goal image only where the pipeline conditions on the last frame too."""
        return task.image is not None and not (task.goal_image is not None and self.first_frame_only)

    def load_pipeline(self) -> Any:
        from diffusers import AutoencoderKLWan, WanImageToVideoPipeline

        kwargs: dict[str, Any] = {}
        if self.vae_dtype:
            kwargs["vae"] = AutoencoderKLWan.from_pretrained(self.model_id, subfolder="vae",
                                                             torch_dtype=pick_dtype(self.vae_dtype, self.device))
        pipe = WanImageToVideoPipeline.from_pretrained(self.model_id, torch_dtype=pick_dtype(self.dtype_name, self.device),
                                                       **kwargs)
        self.first_frame_only = bool(pipe.config.get("expand_timesteps", False))
        return pipe

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video:
        from PIL import Image

        if task.image is None:
            raise ValueError("wan2.2 image-to-video needs the first image")
        pipe = self.pipeline()
        if task.goal_image is not None and self.first_frame_only:
            raise ValueError(f"{self.model_id} conditions on the first frame only (expand_timesteps) and would ignore "
                             "the goal image: route this task to ltx, or use a Wan A14B image-to-video checkpoint")
        first = Image.fromarray(fit_image(task.image, self.height, self.width))
        kwargs: dict[str, Any] = {}
        if task.goal_image is not None:
            import torch

            goal = fit_image(task.goal_image, self.height, self.width)
            kwargs["last_image"] = torch.from_numpy(goal).permute(2, 0, 1)[None].float() / 255.0
        if self.guidance_2 is not None:
            kwargs["guidance_scale_2"] = self.guidance_2
        out = pipe(image=first, **self.call_args(prompt, seed), **kwargs)
        return self.video(out.frames, ["first_image", *(["goal_image"] if "last_image" in kwargs else [])])
