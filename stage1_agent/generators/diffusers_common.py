"""What the local model backends share: device / dtype selection, seeded torch generators, the holder of a
transformers vision-language model and the base of the diffusers video generators."""

from __future__ import annotations

from typing import Any

import numpy as np

from stage1_agent.generators.frames import to_uint8_frames
from stage1_agent.records import Prompt, Video


def pick_device(device: str | None) -> str:
    import torch

    if device:
        return device
    return "cuda" if torch.cuda.is_available() else "cpu"


def pick_dtype(dtype: str | None, device: str) -> Any:
    import torch

    if dtype:
        return getattr(torch, dtype)
    return torch.bfloat16 if device.startswith("cuda") else torch.float32


def seeded(device: str, seed: int) -> Any:
    import torch

    return torch.Generator(device="cpu" if not device.startswith("cuda") else device).manual_seed(int(seed))


def load_vl_model(model_id: str, model_class: Any, device: str | None, dtype: str | None) -> tuple[Any, Any]:
    """(processor, model) of a transformers vision-language checkpoint, in eval mode on `device`."""
    from transformers import AutoProcessor

    resolved = pick_device(device)
    processor = AutoProcessor.from_pretrained(model_id)
    model = model_class.from_pretrained(model_id, dtype=pick_dtype(dtype, resolved)).to(resolved).eval()
    return processor, model


class LocalVLModel:
    """A transformers vision-language checkpoint held by a backend: loaded by name on first use, moved back to
    its device when it runs again, and to host memory while another model runs (`residency`)."""

    model_class = "AutoModelForImageTextToText"  # a transformers class name

    def __init__(self, model_id: str, device: str | None, dtype: str | None) -> None:
        self.model_id, self.device_name, self.dtype_name = model_id, device, dtype
        self._model: Any = None
        self._processor: Any = None

    def _load(self) -> None:
        from stage1_agent.residency import move_module

        if self._model is None:
            import transformers

            self._processor, self._model = load_vl_model(self.model_id, getattr(transformers, self.model_class),
                                                         self.device_name, self.dtype_name)
        else:
            move_module(self._model, pick_device(self.device_name))

    def to_host(self) -> None:
        """Weights to host memory while another model runs (see `residency`)."""
        from stage1_agent.residency import move_module

        if self._model is not None:
            move_module(self._model, "cpu")


class DiffusersVideoGenerator:
    """What the diffusers image-to-video backends share: the pipeline loaded by name on first use (VAE tiled,
    optionally offloaded), moved between device and host memory (`residency`), and the call arguments that
    every such pipeline takes. Subclasses build the pipeline and add their own conditioning."""

    name = "diffusers"

    def __init__(self, model_id: str, *, num_frames: int, fps: int, height: int, width: int,
                 num_inference_steps: int, guidance_scale: float, device: str | None, dtype: str | None,
                 max_sequence_length: int, vae_tiling: bool = True, cpu_offload: bool = False) -> None:
        self.model_id = model_id
        self.num_frames, self.height, self.width, self.fps = num_frames, height, width, fps
        self.steps, self.guidance = num_inference_steps, guidance_scale
        self.device = pick_device(device)
        self.dtype_name = dtype
        self.max_sequence_length = max_sequence_length
        self.vae_tiling, self.cpu_offload = vae_tiling, cpu_offload
        self._pipe: Any = None

    def load_pipeline(self) -> Any:
        """The pipeline from `from_pretrained`, before tiling, placement and the progress bar are set."""
        raise NotImplementedError

    def pipeline(self) -> Any:
        from stage1_agent.residency import move_module

        if self._pipe is None:
            pipe = self.load_pipeline()
            if self.vae_tiling:
                pipe.vae.enable_tiling()
            if self.cpu_offload and self.device.startswith("cuda"):
                pipe.enable_model_cpu_offload()
            else:
                pipe.to(self.device)
            pipe.set_progress_bar_config(disable=True)
            self._pipe = pipe
        elif not self.cpu_offload:
            move_module(self._pipe, self.device)
        return self._pipe

    def to_host(self) -> None:
        """Weights to host memory while another model runs (see `residency`)."""
        from stage1_agent.residency import move_module

        if self._pipe is not None and not self.cpu_offload:
            move_module(self._pipe, "cpu")

    def call_args(self, prompt: Prompt, seed: int) -> dict[str, Any]:
        """The text, size, sampling and seed arguments common to diffusers' video pipelines."""
        return {
            "prompt": prompt.full_text(),
            "negative_prompt": prompt.negative or None,
            "height": self.height,
            "width": self.width,
            "num_frames": self.num_frames,
            "num_inference_steps": self.steps,
            "guidance_scale": self.guidance,
            "generator": seeded(self.device, seed),
            "output_type": "np",
            "max_sequence_length": self.max_sequence_length,
        }

    def video(self, frames: Any, conditioned_on: list[str], **info: Any) -> Video:
        """The clip as uint8 frames, with what conditioned it and its shape in the report."""
        frames = to_uint8_frames(frames)
        return Video(frames=frames, fps=self.fps, generator=self.name,
                     info={"kind": "diffusion", "model": self.model_id, **info, "conditioned_on": conditioned_on,
                           "shape": list(np.shape(frames))})
