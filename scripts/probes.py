"""Bad inputs and faults, each tried the way a user or a sensor would produce it; prints what happens now.

    .venv/bin/python scripts/probes.py            # a markdown table: case | command | outcome (about 2 minutes)

Each row runs the real command (`action-agent ...`) or the real function on the bad input. docs/robustness.md
keeps the table, and the tests named there pin each outcome.
"""

from __future__ import annotations

import json
import os
import shutil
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
sys.path.insert(0, str(ROOT))  # tests.helpers builds the tiny checkpoint
CLI = str(Path(sys.executable).with_name("action-agent"))


def cli(*args: str) -> str:
    """Exit code and what the user reads: the error line, else the command's last output line."""
    proc = subprocess.run([CLI, *args], capture_output=True, text=True, timeout=600, cwd=ROOT)
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    lines = errors or [ln for ln in proc.stdout.splitlines() if ln.strip()] or proc.stderr.strip().splitlines()
    tb = " (traceback)" if "Traceback" in proc.stderr else ""
    return f"exit {proc.returncode}{tb}: {lines[-1][:200] if lines else ''}"


def env_steps(command: list[float], times: int) -> str:
    """How far the robot moves, and how many stops the env counts, for `command` sent `times` times."""
    from actionnav.envs.gym_env import ActionNavEnv
    from actionnav.envs.tasks import make_task_suite

    env = ActionNavEnv(make_task_suite("g1", "val")[0], suite="g1/all", episode_length=times, image_size=16)
    try:
        env.reset(seed=0)
        start = env._sim.pose[:2].copy()
        for _ in range(times):
            *_, info = env.step(np.array(command))
        return f"moved {np.hypot(*(env._sim.pose[:2] - start)):.3f} m, nonfinite_stops {info['nonfinite_stops']:.0f}"
    finally:
        env.close()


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

    def memory_file() -> str:
        from stage1_agent.memory import LongTermMemory

        path = tmp / "memory.json"
        path.write_text('{"version": 2, "pairings": {"g1": {"sim": {"passed": -3, "tried": 4}}}, "tasks": 4}')
        return LongTermMemory(path).snapshot()

    rows = [
        ("Non-finite command, asymmetric action range", "post(NaN) with min (0, -0.2, -1), max (0.8, 0.2, 1)",
         call(post_nan)),
        ("NaN command in the env", "ActionNavEnv.step([nan, 0, 0]) x3", call(lambda: env_steps([np.nan, 0.0, 0.0], 3))),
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
    rows += round_two(tmp, backbones)
    print("| case | command | outcome now |")
    print("|---|---|---|")
    for case, command, outcome in rows:
        print(f"| {case} | `{command}` | {outcome.replace('|', '/')} |")
    return 0


def build_sim(*args: str) -> str:
    """`python -m actionnav.datasets.build_sim ...`: exit code and its error line, else the episode count."""
    proc = subprocess.run([sys.executable, "-m", "actionnav.datasets.build_sim", *args], capture_output=True, text=True,
                          timeout=900, cwd=ROOT)
    if proc.returncode:
        errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln] or proc.stderr.strip().splitlines()[-1:]
        return f"exit {proc.returncode}{' (traceback)' if 'Traceback' in proc.stderr else ''}: {errors[-1][:200]}"
    lines = proc.stdout.splitlines()
    summary = json.loads("\n".join(lines[max(i for i, line in enumerate(lines) if line == "{"):]))
    return f"exit 0: {summary['episodes']} episodes, {summary['this_run_episodes']} built by this run"


def round_two(tmp: Path, backbones: tuple[Path, Path]) -> list[tuple[str, str, str]]:
    """The second round's cases (docs/robustness.md, second table)."""
    import cv2

    from actionnav import schema
    from tests.helpers import save_tiny_checkpoint, write_bad_inputs

    photo = tmp / "room.png"
    from stage1_agent.synthetic import render_room

    cv2.imwrite(str(photo), render_room(0, (96, 96))[..., ::-1])
    write_bad_inputs(tmp, photo)
    task = ["imagine", "--task", "g1_val_straight_line_000"]
    img = ["imagine", "--instruction", "walk forward", "--embodiment", "g1"]

    def out(name: str) -> list[str]:
        return ["--out", str(tmp / name)]

    ckpt = save_tiny_checkpoint(backbones, tmp / "ckpt")

    def reference_length(value: float) -> Callable[[], str]:
        def probe() -> str:
            from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
            from lerobot_flowdit.processor_flowdit import VelocityLimitProcessorStep

            policy = FlowDiTPolicy.from_pretrained(ckpt)
            video = torch.rand(1, 24, 64, 64, 3) * 255
            tokens = torch.randint(4, 60, (1, 77), generator=torch.Generator().manual_seed(0))
            batch = {schema.REFERENCE_VIDEO: video, schema.REFERENCE_LENGTH: torch.tensor([[value]]),
                     schema.LIVE_IMAGE: torch.rand(1, 3, 64, 64), "observation.language.tokens": tokens,
                     "observation.language.attention_mask": torch.ones(1, 77, dtype=torch.long)}
            command = VelocityLimitProcessorStep().action(policy.select_action(batch))
            return f"command {command[0].tolist()} for a 24-frame video"
        return probe

    nan_ckpt, cut_ckpt, bare_ckpt = (tmp / n for n in ("nan_ckpt", "cut_ckpt", "bare_ckpt"))
    for folder in (nan_ckpt, cut_ckpt, bare_ckpt):
        shutil.copytree(ckpt, folder)
    from safetensors.torch import load_file, save_file

    weights = load_file(nan_ckpt / "model.safetensors")
    weights = {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v for k, v in weights.items()}
    save_file(weights, nan_ckpt / "model.safetensors")
    data = (ckpt / "model.safetensors").read_bytes()
    (cut_ckpt / "model.safetensors").write_bytes(data[: len(data) // 2])
    (bare_ckpt / "model.safetensors").unlink()

    def repeat_imagine() -> str:
        runs = []
        for k in range(2):
            cli("imagine", "--task", "g1_val_obstacle_avoidance_000", "--seed", "0",
                "--out", str(tmp / f"again{k}"))
            report = json.loads(next((tmp / f"again{k}").rglob("report.json")).read_text())
            runs.append([(h["generator"], h["scores"]) for h in report["history"]])
        return f"identical histories: {runs[0] == runs[1]} ({len(runs[0])} vs {len(runs[1])} iterations)"

    data_root = tmp / "sim1"
    built = build_sim("--out", str(data_root), "--episodes", "2", "--workers", "0", "--part-size", "1")

    def feature_cache_missing_video() -> str:
        video = next((data_root / "videos").rglob("*.mp4"))
        video.rename(video.with_suffix(".moved"))
        try:
            proc = subprocess.run([sys.executable, "-m", "lerobot_flowdit.feature_cache", "--root", str(data_root),
                                   "--vision-backbone", str(backbones[0]), "--text-encoder", str(backbones[1])],
                                  capture_output=True, text=True, timeout=600, cwd=ROOT)
        finally:
            video.with_suffix(".moved").rename(video)
        error = [ln for ln in proc.stderr.splitlines() if "error" in ln.lower()][-1:] or [""]
        return f"exit {proc.returncode}{' (traceback)' if 'Traceback' in proc.stderr else ''}: {error[0][:200]}"

    rows = [
        ("NaN on one axis in the env", "ActionNavEnv.step([0.8, nan, 0]) x5", call(lambda: env_steps([0.8, np.nan, 0.0], 5))),
        ("NaN reference length", "select_action(reference_length NaN)", call(reference_length(float("nan")))),
        ("Reference length 1e9", "select_action(reference_length 1e9)", call(reference_length(1e9))),
        ("Reference length past the video", "select_action(reference_length 25, 24 frames)",
         call(reference_length(25.0))),
        ("Negative pass threshold", "action-agent imagine --tau -5 ...", cli(*task, "--tau", "-5", *out("t1"))),
        ("NaN pass threshold", "action-agent imagine --tau nan ...", cli(*task, "--tau", "nan", *out("t2"))),
        ("Pass threshold above 100", "action-agent imagine --tau 200 ...", cli(*task, "--tau", "200", *out("t3"))),
        ("No iterations", "action-agent imagine --k-max 0 ...", cli(*task, "--k-max", "0", *out("t4"))),
        ("Negative iterations", "action-agent imagine --k-max -1 ...", cli(*task, "--k-max", "-1", *out("t5"))),
        ("Duplicate task ids", "action-agent suite --tasks twice.jsonl ...",
         cli("suite", "--tasks", str(tmp / "twice.jsonl"), *out("t6"))),
        ("build_sim rerun, other embodiment", "build_sim --out DONE --embodiment wheeled",
         build_sim("--out", str(data_root), "--episodes", "2", "--workers", "0", "--part-size", "1",
                   "--embodiment", "wheeled")),
        ("build_sim rerun, other episode count", "build_sim --out DONE --episodes 3",
         build_sim("--out", str(data_root), "--episodes", "3", "--workers", "0", "--part-size", "1")),
        ("build_sim rerun, same settings", "build_sim --out DONE (same flags)",
         build_sim("--out", str(data_root), "--episodes", "2", "--workers", "0", "--part-size", "1")),
        ("Negative episode count", "build_sim --episodes -3", build_sim("--out", str(tmp / "neg"), "--episodes", "-3")),
        ("Zero episodes", "build_sim --episodes 0", build_sim("--out", str(tmp / "zero"), "--episodes", "0")),
        ("Zero part size", "build_sim --part-size 0", build_sim("--out", str(tmp / "zero"), "--part-size", "0")),
        ("Sim task and a photo", "action-agent imagine --task ID --image X --instruction Y",
         cli(*task, "--image", str(photo), "--instruction", "walk to the door", *out("t7"))),
        ("Truncated JPEG", "action-agent imagine --image truncated.jpg ...",
         cli(*img, "--image", str(tmp / "truncated.jpg"), *out("t8"))),
        ("1x1 image", "action-agent imagine --image tiny.png ...", cli(*img, "--image", str(tmp / "tiny.png"), *out("t9"))),
        ("Memory with more passes than attempts", "action-agent imagine --memory more.json ...",
         cli(*task, "--memory", str(tmp / "more.json"), *out("t10"))),
        ("NaN checkpoint", "action-agent run --policy NAN_CKPT ...",
         cli("run", *task[1:], "--policy", str(nan_ckpt), *out("t11"))),
        ("Same sim task twice, same seed", "action-agent imagine --task g1_val_obstacle_avoidance_000 --seed 0, twice",
         call(repeat_imagine)),
        *[(f"Memory file: {what}", f"action-agent imagine --memory {name} ...",
           cli(*task, "--memory", str(tmp / name), *out(f"m_{name}")))
          for what, name in [("empty", "empty.json"), ("truncated", "truncated.json"), ("{}", "object.json"),
                             ("[]", "list.json"), ("newer version", "newer.json"), ("NaN calibration", "nan.json")]],
        *[(f"Config: {what}", f"action-agent imagine --config {name} ...",
           cli(*task, "--config", str(tmp / name), "--k-max", "1", *out(f"c_{name}")))
          for what, name in [("unknown key", "unknown.yaml"), ("top-level list", "toplist.yaml"),
                             ('tau: "high"', "tau.yaml"), ("generators: egomotion (a string)", "string.yaml")]],
        ("Empty generator list", 'action-agent imagine --generator ","', cli(*task, "--generator", ",", *out("t12"))),
        ("Task file: unknown embodiment", "action-agent suite --tasks emb.jsonl ...",
         cli("suite", "--tasks", str(tmp / "emb.jsonl"), *out("t13"))),
        ("Task file: task without an image", "action-agent suite --tasks noimage.jsonl ...",
         cli("suite", "--tasks", str(tmp / "noimage.jsonl"), *out("t14"))),
        ("Checkpoint without model.safetensors", "action-agent run --policy CKPT ...",
         cli("run", *task[1:], "--policy", str(bare_ckpt), *out("t15"))),
        ("Checkpoint with a truncated model.safetensors", "action-agent run --policy CKPT ...",
         cli("run", *task[1:], "--policy", str(cut_ckpt), *out("t16"))),
        ("feature_cache, one video deleted", "python -m lerobot_flowdit.feature_cache --root DS ...",
         call(feature_cache_missing_video)),
    ]
    assert built.startswith("exit 0"), built
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
