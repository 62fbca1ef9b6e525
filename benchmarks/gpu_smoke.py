"""Every real Stage I backend on CUDA, on tiny random models of the real classes: time and peak memory.

    .venv/bin/python benchmarks/gpu_smoke.py [--dtype bfloat16]     # on a GPU machine
    .venv/bin/python benchmarks/gpu_smoke.py --device cpu --dtype float32   # the same steps on a CPU (no peaks)

Builds tiny Wan 2.2 / LTX-Video pipelines and Qwen3-VL / Qwen2.5-VL (Cosmos-Reason1's class) models
(`stage1_agent/tiny_models.py`), runs each backend once through its own `from_pretrained` path, then
moves the other backends' weights off the device for each in turn (the loop's one-resident-at-a-time rule,
`residency.py`), and prints one table row per step with its time and peak CUDA memory. It checks the code on a GPU, not the models' speed or quality:
the real checkpoints are 10^4 times larger. With the default `--device cuda` it exits 2 where there is none.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    import torch

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dtype", default="bfloat16", choices=["bfloat16", "float16", "float32"])
    parser.add_argument("--device", default="cuda")
    args = parser.parse_args(argv)
    cuda = args.device.startswith("cuda")
    if cuda and not torch.cuda.is_available():
        print("gpu_smoke: no CUDA device here; run it on a machine with a GPU (or pass --device cpu)", file=sys.stderr)
        return 2

    from stage1_agent.evaluators.cosmos_reason1 import CosmosReason1Evaluator
    from stage1_agent.generators.ltx import LTXGenerator
    from stage1_agent.generators.wan import WanGenerator
    from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules
    from stage1_agent.records import Prompt, Task, Video
    from stage1_agent.residency import release_others
    from stage1_agent.synthetic import render_room
    from stage1_agent.tiny_models import save_tiny_ltx, save_tiny_qwen2_5_vl, save_tiny_qwen3_vl, save_tiny_wan
    from stage1_agent.vlms.qwen3_vl import Qwen3VLPrompter

    root = Path(tempfile.mkdtemp(prefix="gpu_smoke_"))
    dev, dt = args.device, args.dtype
    backends = {
        "wan2.2": WanGenerator(model_id=str(save_tiny_wan(root / "w")), num_frames=9, height=64, width=64,
                               num_inference_steps=2, device=dev, dtype=dt, max_sequence_length=16),
        "ltx": LTXGenerator(model_id=str(save_tiny_ltx(root / "l")), num_frames=9, height=64, width=64,
                            num_inference_steps=2, device=dev, dtype=dt, max_sequence_length=16),
        "qwen3-vl": Qwen3VLPrompter(model_id=str(save_tiny_qwen3_vl(root / "q")), device=dev, dtype=dt,
                                    max_new_tokens=8, retries=0),
        "cosmos-reason1": CosmosReason1Evaluator(model_id=str(save_tiny_qwen2_5_vl(root / "c")), device=dev, dtype=dt,
                                                 frames=4, max_new_tokens=8),
    }
    task = Task("smoke", "Walk forward and stop at the door", "g1", image=render_room(0, (64, 64)))
    goal_task = Task("smoke_goal", "Fly to the door", "drone", image=render_room(1, (64, 64)),
                     goal_image=render_room(2, (64, 64)))
    memory = MemoryView(load_rules(), LongTermMemory(None), ShortTermMemory())
    clip = Video(np.stack([render_room(i % 3, (64, 64)) for i in range(9)]), 10, "smoke")

    steps = [
        ("wan2.2 generate", lambda: backends["wan2.2"].generate(task, Prompt("walk forward"), seed=0)),
        ("ltx generate (first + goal keyframe)", lambda: backends["ltx"].generate(goal_task, Prompt("fly forward"), seed=0)),
        ("qwen3-vl prompt", lambda: _expect_reply_error(lambda: backends["qwen3-vl"].build_prompt(task, "wan2.2", memory))),
        ("cosmos-reason1 judge", lambda: backends["cosmos-reason1"].evaluate(task, clip, Prompt("walk"))),
    ]
    for name in backends:  # the loop's phases: each backend alone on the GPU in turn
        steps.append((f"resident: {name}", lambda n=name: release_others(backends[n], backends.values())))
    where = torch.cuda.get_device_name() if cuda else "CPU"
    print(f"| step | seconds | peak CUDA GB | note |  ({where}, {dt})")
    print("|---|---:|---:|---|")
    failed = 0
    for name, run in steps:
        if cuda:
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
        start = time.perf_counter()
        try:
            out = run()
            note = _describe(out)
        except Exception as err:  # noqa: BLE001 - a smoke run reports every failure and goes on
            failed += 1
            note = f"FAILED {type(err).__name__}: {str(err)[:120]}"
        if cuda:
            torch.cuda.synchronize()
        peak = f"{torch.cuda.max_memory_allocated() / 2**30:.3f}" if cuda else "n/a"
        print(f"| {name} | {time.perf_counter() - start:.2f} | {peak} | {note} |")
    return 1 if failed else 0


def _expect_reply_error(call):
    """Random weights cannot write a valid prompt: the bounded retries must end in ModelReplyError."""
    from stage1_agent.openai_client import ModelReplyError

    try:
        call()
    except ModelReplyError:
        return "ModelReplyError after bounded retries (expected on random weights)"
    return "a prompt (unexpected on random weights)"


def _describe(out) -> str:
    if out is None:
        return ""
    if isinstance(out, str):
        return out
    frames = getattr(out, "frames", None)
    if frames is not None:
        return f"frames {tuple(np.shape(frames))}, conditioned on {out.info.get('conditioned_on')}"
    scores = getattr(out, "scores", "n/a")
    return f"verdict {'missing' if scores is None else scores}"


if __name__ == "__main__":
    raise SystemExit(main())
