"""One large model on the accelerator at a time.

Stage I's paper models (Wan 2.2 / LTX-Video, Qwen3-VL, Cosmos-Reason1) hold roughly 70 GB of bf16 weights
together, more than one 80 GB GPU leaves after activations. The loop runs them in phases (prompt, generate,
judge), so before a phase it moves every other model-backed backend's weights to host memory (`to_host`);
the backend in use moves its own back when it runs. On a CPU-only machine both are no-ops.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

# Approximate bf16 weight sizes (GB) of the default checkpoints, for the printed plan (parameters x 2 bytes).
WEIGHTS_GB = {
    "Wan-AI/Wan2.2-TI2V-5B-Diffusers": 22.0,  # 5B transformer + UMT5-XXL text encoder (+ float32 VAE)
    "Lightricks/LTX-Video-0.9.5": 14.0,  # 2B transformer + T5-XXL text encoder
    "Qwen/Qwen3-VL-8B-Instruct": 17.5,
    "nvidia/Cosmos-Reason1-7B": 16.6,
}


def release_others(active: Any, components: Iterable[Any]) -> None:
    """Move the weights of every model-backed component except `active` off the accelerator."""
    for component in components:
        if component is not active and hasattr(component, "to_host"):
            component.to_host()


def memory_plan(components: Iterable[Any]) -> str:
    """What the loop will hold on the accelerator: each model's weights, and the peak with one resident."""
    rows = [(type(c).__name__, getattr(c, "model_id", "")) for c in components if hasattr(c, "to_host")]
    if not rows:
        return "no model-backed backend: nothing on an accelerator"
    sizes = [WEIGHTS_GB.get(model_id) for _, model_id in rows]
    lines = [f"  {name:28s} {model_id:40s} {'~%.0f GB' % gb if gb else 'size unknown'}"
             for (name, model_id), gb in zip(rows, sizes, strict=True)]
    known = [gb for gb in sizes if gb]
    peak = f"~{max(known):.0f} GB of weights at a time (all together ~{sum(known):.0f} GB)" if known else "unknown"
    return "\n".join(["Stage I accelerator plan: one model resident at a time, the others in host memory", *lines,
                      f"  peak: {peak}, plus activations (VAE decode tiled)"])


def move_module(module: Any, device: str) -> None:
    """`module.to(device)` when it is not there yet, and free the cache it leaves behind on CUDA."""
    import torch

    current = str(getattr(module, "device", device))
    if current.split(":")[0] == device.split(":")[0]:
        return
    module.to(device)
    if device == "cpu" and torch.cuda.is_available():
        torch.cuda.empty_cache()
