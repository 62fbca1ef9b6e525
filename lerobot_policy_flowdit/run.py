"""`action-agent run`: instruction in, velocities out.

Stage I imagines and validates the reference video; FlowDiT turns it into a timed sequence of
velocity commands at the control rate (open loop), written as `commands.csv` / `commands.json` with the
Stage I report beside them. With `--task` (a sim task) the commands are also executed in MuJoCo, open or
closed loop, and the episode is saved as a rerun recording.

    action-agent run --instruction "walk toward the table" --image room.jpg --embodiment g1 --policy CKPT
    action-agent run --task g1_val_straight_000 --policy CKPT --closed-loop
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch


def make_task(args: argparse.Namespace) -> Any:
    """The Stage I task from --task, or from --instruction / --image / --embodiment (`InputError` if unusable)."""
    from stage1_agent.tasks import task_from_flags

    return task_from_flags(task=args.task, instruction=args.instruction, image=args.image, embodiment=args.embodiment)


def imagine(args: argparse.Namespace, cfg: Any, task: Any, out: Path) -> tuple[dict[str, Any], np.ndarray, int]:
    """Run the Stage I loop (settings `cfg`) on `task`; returns (report, frames (T, H, W, 3), fps)."""
    from stage1_agent.runner import imagine_task, loop_for

    result, report = imagine_task(loop_for(cfg, out), task, out / "stage1", cfg)
    if result.best_video is None:
        raise SystemExit(f"Stage I produced no video for {task.task_id} ({result.stopped or 'no clip came back'}); "
                         f"see {out / 'stage1'}")
    if not result.passed and not args.allow_unvalidated:
        raise SystemExit(
            f"Stage I did not validate a video in {result.num_iterations} iterations (best scores "
            f"{report['scores']}); rerun with other backends or pass --allow-unvalidated to use the best one."
        )
    return report, result.best_video.frames, result.best_video.fps


def policy_problem(path: str) -> str | None:
    """Why `path` cannot be the FlowDiT checkpoint `run` needs (checked before Stage I spends minutes), or None."""
    folder = Path(path)
    if not folder.exists():
        if re.fullmatch(r"[\w.-]+/[\w.-]+", path):  # a Hub id: from_pretrained fetches it
            return None
        return f"--policy {path}: no such folder (give a pretrained_model folder or a Hub id like you/flowdit-g1)"
    config = folder / "config.json"
    if not config.is_file():
        return (f"--policy {path} holds no config.json: give the pretrained_model folder "
                "(e.g. outputs/train/checkpoints/last/pretrained_model)")
    try:
        kind = json.loads(config.read_text()).get("type")
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
        return f"--policy {path}: config.json is not a policy configuration"
    if kind != "flowdit":
        return f"--policy {path} is a {kind!r} policy; action-agent run executes FlowDiT checkpoints"
    missing = [n for n in ("model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json")
               if not (folder / n).is_file()]
    if missing:
        return f"--policy {path} lacks {', '.join(missing)}: save it with lerobot-train, which writes the weights and processors"
    return weights_problem(folder / "model.safetensors")


def weights_problem(weights: Path) -> str | None:
    """Why a checkpoint's `model.safetensors` cannot drive a robot (truncated, or non-finite weights), or None."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(weights), framework="pt") as fh:
            for name in fh.keys():
                if not bool(torch.isfinite(fh.get_tensor(name)).all()):
                    return (f"--policy {weights.parent}: weight {name} in model.safetensors is not finite (NaN/inf); "
                            "the checkpoint would only command stops: train again or pick an earlier checkpoint")
    except (SafetensorError, OSError, RuntimeError) as err:
        return f"--policy {weights.parent}: model.safetensors is truncated or damaged ({err}); copy or save it again"
    return None


def load_policy(path: str, closed_loop: bool):
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy

    policy = FlowDiTPolicy.from_pretrained(path)
    policy.config.closed_loop = closed_loop
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=path)
    return policy, pre, post


def reference_observation(frames: np.ndarray, instruction: str) -> dict[str, Any]:
    """An env-style observation holding the whole reference (what lerobot-eval hands the policy)."""
    from actionnav import schema

    video = torch.from_numpy(np.ascontiguousarray(frames)).float()[None]  # (1, T, H, W, 3), 0..255
    first = torch.from_numpy(np.ascontiguousarray(frames[0])).permute(2, 0, 1).float()[None] / 255.0
    return {
        schema.REFERENCE_VIDEO: video,
        schema.REFERENCE_LENGTH: torch.tensor([[float(len(frames))]]),
        schema.LIVE_IMAGE: first,
        schema.STATE: torch.zeros(1, len(schema.STATE_NAMES)),
        "task": [instruction],
    }


def write_commands(out: Path, commands: np.ndarray, fps: int, limits: dict[str, float]) -> None:
    """commands.csv / commands.json: time, normalised command, and physical units from the limits."""
    rows = []
    for i, (vx, vy, om) in enumerate(commands.tolist()):
        rows.append({"step": i, "t_s": round(i / fps, 4), "x.vel": vx, "y.vel": vy, "theta.vel": om,
                     "vx_mps": vx * limits["vx_max"], "vy_mps": vy * limits["vy_max"],
                     "omega_radps": om * limits["omega_max"]})
    with (out / "commands.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / "commands.json").write_text(json.dumps({"fps": fps, "limits": limits, "commands": rows}, indent=1))


def execute_in_sim(policy, pre, post, nav_task, frames: np.ndarray, out: Path, stage1_iterations,
                   max_steps: int | None = None) -> dict[str, Any]:
    """Run the episode in MuJoCo with the imagined reference; save metrics and a rerun recording."""
    from lerobot.envs.utils import preprocess_observation

    from actionnav.envs.gym_env import ActionNavEnv
    from lerobot_flowdit.viz import EpisodeLog, frame_dump, save_recording

    env = ActionNavEnv(nav_task, nav_task.category, reference_video=frames,
                       episode_length=max_steps or nav_task.max_steps, reference_frames=len(frames))
    obs, _ = env.reset(seed=0)
    policy.reset()
    live, executed, chunks, poses, info = [obs["pixels"]["front"]], [], [], [obs["agent_pos"]], {}
    done = False
    while not done:
        batched = {"pixels": {cam: im[None] for cam, im in obs["pixels"].items()},
                   **{k: v[None] for k, v in obs.items() if k != "pixels"}}
        batch = {**preprocess_observation(batched), "task": [nav_task.instruction]}
        with torch.no_grad():
            action = post(policy.select_action(pre(batch)))[0].numpy()
        chunks.append(policy.last_chunk[0].numpy())
        obs, _, terminated, truncated, info = env.step(action)
        executed.append(action)
        live.append(obs["pixels"]["front"])
        poses.append(obs["agent_pos"])
        done = terminated or truncated
    metrics = {k: v for k, v in info.items() if isinstance(v, (int, float, bool))}
    expert = env.expert
    episode = EpisodeLog(
        name=nav_task.task_id, instruction=nav_task.instruction, executed=np.array(executed),
        path=np.array(poses)[:, :2], reference_frames=frames, live_frames=np.array(live), chunks=np.array(chunks),
        expert_path=expert.poses[:, :2], goal=(*nav_task.goal.position, nav_task.goal.radius), metrics=metrics,
        stage1_iterations=stage1_iterations,
    )
    frame_dump(save_recording([episode], out / "episode.rrd"), out / "episode.png")
    env.close()
    return metrics


def main(argv: list[str] | None = None) -> int:
    from stage1_agent.cli import output_problem
    from stage1_agent.config import Stage1Config, add_backend_args
    from stage1_agent.records import InputError

    from actionnav import schema
    from actionnav.envs.embodiments import get_embodiment

    parser = argparse.ArgumentParser(prog="action-agent run", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--instruction")
    parser.add_argument("--image", help="first-person photo I_0")
    parser.add_argument("--embodiment", choices=["g1", "wheeled", "drone"])
    parser.add_argument("--task", help="a sim task id instead of a photo: the commands are also executed")
    parser.add_argument("--policy", required=True, help="FlowDiT checkpoint (folder or Hub id)")
    parser.add_argument("--out", type=Path, default=Path("outputs/run"))
    parser.add_argument("--closed-loop", action="store_true", help="condition on the live camera (sim tasks)")
    parser.add_argument("--max-steps", type=int, default=None, help="episode cap in sim (default: the task's)")
    parser.add_argument("--allow-unvalidated", action="store_true", help="use Stage I's best video even if it failed")
    add_backend_args(parser)
    args = parser.parse_args(argv)
    if args.closed_loop and not args.task:
        parser.error("--closed-loop needs a live camera: use it with --task (a sim task)")
    from stage1_agent.video_io import resample

    problem = policy_problem(args.policy) or output_problem(args.out)
    if problem:
        parser.error(problem)
    try:
        cfg = Stage1Config.from_args(args)
        task = make_task(args)
    except InputError as err:
        parser.error(str(err))
    policy, pre, post = load_policy(args.policy, args.closed_loop)  # before Stage I spends minutes imagining
    args.out.mkdir(parents=True, exist_ok=True)
    report, frames, fps = imagine(args, cfg, task, args.out)
    reference = resample(frames, fps, schema.FPS) if fps != schema.FPS else frames  # one frame per control step
    start = time.perf_counter()
    with torch.no_grad():
        normalised = policy.open_loop_commands(pre(reference_observation(reference, task.instruction)))[0]
        commands = post(normalised).numpy()
    seconds = time.perf_counter() - start
    stops = np.all((commands == 0) & np.signbit(commands), axis=1)
    emb = get_embodiment(task.embodiment)
    write_commands(args.out, commands, schema.FPS,
                   {"vx_max": emb.vx_max, "vy_max": emb.vy_max, "omega_max": emb.omega_max})
    summary: dict[str, Any] = {
        "task_id": task.task_id, "instruction": task.instruction, "embodiment": task.embodiment,
        "stage1": {k: report[k] for k in ("passed", "iterations", "scores", "generator")},
        "commands": len(commands), "control_hz": schema.FPS, "flowdit_seconds": round(seconds, 3),
        "stop_commands": int(stops.sum()),  # non-finite outputs turned into safety stops (-0.0 on every axis)
    }
    if stops.any():
        print(f"action-agent run: warning: {int(stops.sum())} of {len(commands)} commands are safety stops "
              "(the policy gave NaN/inf there); see run.json", file=sys.stderr)
    if args.task:
        summary["execution"] = execute_in_sim(policy, pre, post, task.sim_task, reference, args.out,
                                              report.get("history", []), args.max_steps)
        summary["execution"]["mode"] = "closed_loop" if args.closed_loop else "open_loop"
        summary["rerun"] = str(args.out / "episode.rrd")
        summary["rerun_frames"] = str(args.out / "episode.png")
    (args.out / "run.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
