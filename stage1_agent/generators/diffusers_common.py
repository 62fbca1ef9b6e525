"""Device / dtype selection and seeded torch generators shared by the diffusers backends."""

from __future__ import annotations

from typing import Any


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
