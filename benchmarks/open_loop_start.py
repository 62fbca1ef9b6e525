"""Where open loop goes wrong: the first commands of a route that starts with a turn from rest.

    python benchmarks/open_loop_start.py --policy CKPT [--dataset data/g1_450] [--split val]
        [--category obstacle_avoidance] [--tasks 4] [--head 5]

For each task the checkpoint's open-loop commands (one plan per step from the expert rehearsal's video,
as `action-agent run` executes them) are replayed in the env, then replayed again with their first
`--head` commands replaced by the expert's own. It prints, per task, the mean |omega| the expert and the
policy command over those first steps and how each replay ends (success, or the step it collided at).
With `--dataset`, it also prints the share of the dataset's episodes whose first command turns hard
(|omega| > 0.5), i.e. how common such starts are in training. Simulator truth is read only to score the
replays, as lerobot-eval does.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

import numpy as np
import torch

from actionnav.envs.gym_env import ActionNavEnv
from actionnav.envs.tasks import make_task_suite
from lerobot_policy_flowdit.run import load_policy, reference_observation


def replay(env: ActionNavEnv, commands: np.ndarray) -> str:
    """'success at N' / 'collided at N' / 'ends at N': how the normalised commands play out from the start."""
    env.reset()
    for step, command in enumerate(commands, 1):
        _, _, terminated, truncated, info = env.step(command)
        if terminated or truncated:
            return f"{'success' if info['is_success'] else 'collided' if info['collided'] else 'ends'} at {step}"
    return f"ends at {len(commands)}"


def hard_start_share(dataset: Path) -> float:
    """Share of the dataset's episodes whose first command has |omega| > 0.5 (normalised)."""
    import pandas as pd

    firsts = []
    for path in sorted((dataset / "data").glob("*/*.parquet")):
        frame = pd.read_parquet(path, columns=["frame_index", "action"])
        firsts += [a[2] for a, i in zip(frame["action"], frame["frame_index"], strict=True) if i == 0]
    return float(np.mean(np.abs(firsts) > 0.5)) if firsts else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True, help="a FlowDiT pretrained_model folder")
    ap.add_argument("--dataset", type=Path, default=None, help="the training dataset, for the share of hard starts")
    ap.add_argument("--split", default="val")
    ap.add_argument("--category", default="obstacle_avoidance")
    ap.add_argument("--tasks", type=int, default=4)
    ap.add_argument("--head", type=int, default=5, help="first commands replaced by the expert's")
    ap.add_argument("--seed", type=int, default=0, help="seeds the policy's sampling noise")
    a = ap.parse_args(argv)
    torch.manual_seed(a.seed)
    policy, pre, post = load_policy(a.policy, closed_loop=False)
    if a.dataset is not None:
        print(f"episodes of {a.dataset.name} starting with |omega| > 0.5: {100 * hard_start_share(a.dataset):.0f}%")
    print(f"| task | expert mean abs(omega), first {a.head} | policy | policy replay | "
          f"with the expert's first {a.head} |")
    print("|---|---:|---:|---|---|")
    for task in make_task_suite("g1", a.split, a.category)[: a.tasks]:
        env = ActionNavEnv(task, task.category)  # one rehearsal per task: every reset replays the same start
        reference, expert = env.padded_reference(), env.expert.commands
        with torch.no_grad():
            obs = pre(reference_observation(reference[: len(expert)], task.instruction))
            commands = post(policy.open_loop_commands(obs))[0].numpy()
        mixed = commands.copy()
        mixed[: a.head] = expert[: a.head]
        print(f"| {task.task_id} | {np.abs(expert[: a.head, 2]).mean():.2f} | {np.abs(commands[: a.head, 2]).mean():.2f} | "
              f"{replay(env, commands)} | {replay(env, mixed)} |")
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
