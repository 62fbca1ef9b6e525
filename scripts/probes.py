"""Bad inputs and faults, each tried the way a user or a sensor would produce it; prints what happens now.

    .venv/bin/python scripts/probes.py            # a markdown table: case | command | outcome (about 2 minutes)

Each row runs the real command (`action-agent ...`) or the real function on the bad input. docs/robustness.md
keeps the table, and the tests named there pin each outcome.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import traceback
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CLI = str(Path(sys.executable).with_name("action-agent"))


def cli(*args: str) -> str:
    """Exit code and what the user reads: the error line, else the command's last output line."""
    proc = subprocess.run([CLI, *args], capture_output=True, text=True, timeout=600, cwd=ROOT)
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    lines = errors or [ln for ln in proc.stdout.splitlines() if ln.strip()] or proc.stderr.strip().splitlines()
    tb = " (traceback)" if "Traceback" in proc.stderr else ""
    return f"exit {proc.returncode}{tb}: {lines[-1][:200] if lines else ''}"


def call(fn: Callable[[], object]) -> str:
    try:
        return f"returns {fn()}"
    except Exception as err:  # noqa: BLE001 - the outcome being probed
        where = traceback.extract_tb(err.__traceback__)[-1]
        return f"{type(err).__name__} ({Path(where.filename).name}): {str(err)[:200]}"


def main() -> int:
    from actionnav import schema
    from lerobot_flowdit.tiny_backbones import save_tiny_backbones

    tmp = Path(tempfile.mkdtemp(prefix="probes_"))
    (tmp / "a_file").write_text("x")
    (tmp / "text.png").write_text("not an image")
    (tmp / "tasks.jsonl").write_text('{"instruction": "walk"\n')
    backbones = save_tiny_backbones(tmp / "backbones")
    photo = ["--instruction", "walk forward", "--embodiment", "g1"]
    task = ["--task", "g1_val_straight_line_000"]

    def post_nan() -> str:
        from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
        from lerobot_flowdit.processor_flowdit import make_flowdit_pre_post_processors

        cfg = FlowDiTConfig(vision_backbone=str(backbones[0]), text_encoder=str(backbones[1]), model_preset="tiny",
                            device="cpu")
        stats = {schema.ACTION: {"min": torch.tensor([0.0, -0.2, -1.0]), "max": torch.tensor([0.8, 0.2, 1.0])}}
        _, post = make_flowdit_pre_post_processors(cfg, dataset_stats=stats)
        return f"vx, vy, omega = {post(torch.tensor([[float('nan'), 0.0, 0.0]]))[0].tolist()}"

    def float_frame() -> str:
        from actionnav.datasets.convert_common import as_rgb_uint8

        frame = np.full((4, 4, 3), 0.5, np.float32)
        return f"pixel value {int(as_rgb_uint8(frame)[0, 0, 0])} (0.5 of white)"

    def layout_rule() -> str:
        from lerobot_flowdit.encoders import prepare_frames

        unit = torch.rand(1, 3, 8, 8)
        same = torch.allclose(prepare_frames(unit * 255, 8), prepare_frames(unit, 8), atol=1e-5)
        return f"0..255 channel-first read like 0..1: {same}"

    def grey_frame() -> str:
        from lerobot_flowdit.encoders import prepare_frames

        return prepare_frames(torch.rand(1, 1, 8, 8), 8).shape

    def empty_reference() -> str:
        from actionnav.envs.reference import resize_frames

        return resize_frames(np.zeros((0, 8, 8, 3), np.uint8), 8).shape

    def env_nan() -> str:
        from actionnav.envs.gym_env import ActionNavEnv
        from actionnav.envs.tasks import make_task_suite

        env = ActionNavEnv(make_task_suite("g1", "val")[0], suite="g1/all", episode_length=3, image_size=16)
        try:
            env.reset(seed=0)
            start = env._sim.pose[:2].copy()
            for _ in range(3):
                *_, info = env.step(np.array([np.nan, 0.0, 0.0]))
            return f"moved {np.hypot(*(env._sim.pose[:2] - start)):.3f} m, nonfinite_stops {info['nonfinite_stops']:.0f}"
        finally:
            env.close()

    def memory_file() -> str:
        from stage1_agent.memory import LongTermMemory

        path = tmp / "memory.json"
        path.write_text('{"version": 2, "pairings": {"g1": {"sim": {"passed": -3, "tried": 4}}}, "tasks": 4}')
        return LongTermMemory(path).snapshot()

    rows = [
        ("Non-finite command, asymmetric action range", "post(NaN) with min (0, -0.2, -1), max (0.8, 0.2, 1)",
         call(post_nan)),
        ("NaN command in the env", "ActionNavEnv.step([nan, 0, 0]) x3", call(env_nan)),
        ("Float frame in [0, 1] (converters)", "as_rgb_uint8(float32 0.5)", call(float_frame)),
        ("Frame scale vs layout", "prepare_frames(0..255 channel-first)", call(layout_rule)),
        ("1-channel frame into the policy", "prepare_frames((1, 1, 8, 8))", call(grey_frame)),
        ("Reference video of length 0", "resize_frames(zeros (0, 8, 8, 3))", call(empty_reference)),
        ("Invalid long-term memory file", "LongTermMemory(file with a negative count)", call(memory_file)),
        ("Whitespace-only instruction", "action-agent imagine --instruction '   ' ...",
         cli("imagine", *task, "--instruction", "   ", "--out", str(tmp / "o1"))),
        ("Instruction in another language", "action-agent imagine --instruction 'Geh zur Tür' ...",
         cli("imagine", *task, "--instruction", "Geh zur Tür", "--out", str(tmp / "o2"))),
        ("Negation", "action-agent imagine --instruction 'Do not move' ...",
         cli("imagine", *task, "--instruction", "Do not move", "--out", str(tmp / "o3"))),
        ("Missing image file", "action-agent imagine --image missing.png ...",
         cli("imagine", *photo, "--image", str(tmp / "missing.png"), "--out", str(tmp / "o4"))),
        ("Non-image file", "action-agent imagine --image text.png ...",
         cli("imagine", *photo, "--image", str(tmp / "text.png"), "--out", str(tmp / "o5"))),
        ("Output path is a file", "action-agent imagine --out a_file ...",
         cli("imagine", *task, "--out", str(tmp / "a_file"))),
        ("Unknown sim task id", "action-agent imagine --task g1_val_x_9 ...",
         cli("imagine", "--task", "g1_val_x_9", "--out", str(tmp / "o6"))),
        ("Unknown backend name", "action-agent imagine --vlm gpt ...",
         cli("imagine", *task, "--vlm", "gpt", "--out", str(tmp / "o7"))),
        ("Task file that does not parse", "action-agent suite --tasks broken.jsonl ...",
         cli("suite", "--tasks", str(tmp / "tasks.jsonl"), "--out", str(tmp / "o8"))),
        ("Policy folder missing", "action-agent run --policy nowhere ...",
         cli("run", *task, "--policy", str(tmp / "nowhere"), "--out", str(tmp / "o9"))),
    ]
    print("| case | command | outcome now |")
    print("|---|---|---|")
    for case, command, outcome in rows:
        print(f"| {case} | `{command}` | {outcome.replace('|', '/')} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
