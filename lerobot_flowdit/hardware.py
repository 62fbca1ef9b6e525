"""What the machine's arithmetic units make fast."""

from __future__ import annotations

import functools
import platform
from pathlib import Path

import torch

_CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def _cpuinfo(field: str) -> list[str]:
    """The values of one /proc/cpuinfo field, one per core (none where the file is not there)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return []
    return [line.split(":", 1)[1].strip() for line in text.splitlines() if line.split(":", 1)[0].strip() == field]


@functools.cache
def cpu_flags() -> frozenset[str]:
    """The CPU feature flags the kernel reports."""
    return frozenset(word for value in _cpuinfo("flags") for word in value.split())


def cpu_name() -> str:
    """The CPU's model name, for benchmark headers."""
    names = _cpuinfo("model name")
    return names[0] if names else (platform.processor() or platform.machine())


def native_bf16(device: str) -> bool:
    """Whether bf16 autocast is likely faster than fp32 on `device`.

    GPUs with bf16 support, and CPUs with AMX or AVX-512 BF16 instructions. Elsewhere (AVX2-only CPUs,
    for example) PyTorch emulates bf16 convolutions and matmuls, and training under autocast is many
    times slower than in fp32.
    """
    kind = torch.device(device).type
    if kind == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if kind == "cpu":
        return any(flag in cpu_flags() for flag in _CPU_BF16_FLAGS)
    return False


def int8_copy(module: torch.nn.Module, flag: str) -> torch.nn.Module:
    """A dynamically int8-quantized copy of `module`'s linears (CPU only; `flag` names the option in errors)."""
    if next(module.parameters()).device.type != "cpu":
        raise ValueError(f"{flag}='int8' is for CPUs; use 'bfloat16' on accelerators.")
    return torch.ao.quantization.quantize_dynamic(module, {torch.nn.Linear}, dtype=torch.qint8)  # copies
