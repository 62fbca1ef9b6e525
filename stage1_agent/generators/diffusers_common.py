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
