"""Does a policy fit its own training data? Teacher-forced action accuracy on its training episodes and
closed-loop SR on training-split scenes, for FlowDiT and for LeRobot's `diffusion` / `multi_task_dit`.

    python benchmarks/fit_check.py --policy CKPT [--policy CKPT ...] [--episodes 10] [--tasks-per-category 16]
                                   [--out outputs/fit_check]

Each checkpoint's `train_config.json` names the dataset and the episodes it trained on; the first
`--episodes` of those are replayed frame by frame in order:

- FlowDiT samples its first action from each frame's reference window (`benchmarks/action_accuracy.py`, open
  loop: the inverse-dynamics skill it learned);
- a LeRobot policy gets each frame's observation through its own pre-processor and `select_action`, as
  lerobot-eval hands it env observations (its observation queue is reset at every episode start).

The policy's action is compared with the recorded expert command: correlation, regression slope and mean
absolute error per channel, in command units. Then `lerobot-eval` runs the policy on the G1 suite's train
split (`--tasks-per-category` tasks of each category; FlowDiT in closed loop, a baseline with the env flags
it trained with, `report.baseline_env`). A policy that cannot reproduce its own training commands or solve
scenes like the ones it trained in has not fitted; one that does and still fails on val does not generalise.
Finished evaluations are reused on a rerun. Writes `fit_check.md` and `fit_check.json` under `--out`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

import numpy as np
import torch
from tqdm import tqdm

from actionnav import schema
from benchmarks.action_accuracy import action_accuracy, channel_stats


def training_data(checkpoint: Path) -> tuple[str, Path, list[int]]:
    """(repo_id, root, episodes) the checkpoint trained on, from its train_config.json."""
    cfg_file = checkpoint / "train_config.json"
    if not cfg_file.exists():
        raise SystemExit(f"{checkpoint} has no train_config.json: pass a pretrained_model folder that lerobot-train saved")
    data = json.loads(cfg_file.read_text())["dataset"]
    root = Path(data["root"])
    if not (root / "meta" / "info.json").exists():
        raise SystemExit(f"{checkpoint} trained on {root}, which is not there any more: rebuild that dataset first")
    if data.get("episodes"):
        episodes = [int(e) for e in data["episodes"]]
    else:
        episodes = list(range(int(json.loads((root / "meta" / "info.json").read_text())["total_episodes"])))
    return str(data["repo_id"]), root, episodes


def policy_type(checkpoint: Path) -> str:
    return str(json.loads((checkpoint / "config.json").read_text())["type"])


def lerobot_teacher_forced(checkpoint: Path, kind: str, dataset) -> dict[str, dict[str, float]]:
    """Per-channel stats of a LeRobot policy (`kind`)'s `select_action` on every frame of `dataset`, in episode order."""
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    policy = get_policy_class(kind).from_pretrained(checkpoint)
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    wanted = set(policy.config.input_features)
    predicted, expert, episode = [], [], None
    torch.manual_seed(0)
    for i in tqdm(range(len(dataset)), desc=f"teacher-forced {kind}", unit="frame"):
        item = dataset[i]
        if int(item["episode_index"]) != episode:
            episode = int(item["episode_index"])
            policy.reset()
        batch = {k: v[None] for k, v in item.items() if k in wanted}
        batch["task"] = [item["task"]]
        with torch.no_grad():
            action = post(policy.select_action(pre(batch)))
        predicted.append(action.reshape(-1)[: len(schema.ACTION_NAMES)].numpy())
        expert.append(item[schema.ACTION].reshape(-1)[: len(schema.ACTION_NAMES)].numpy())
    return channel_stats(np.stack(expert), np.stack(predicted))


def flowdit_teacher_forced(checkpoint: Path, repo_id: str, root: Path, episodes: list[int]) -> dict[str, dict[str, float]]:
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.factory import resolve_delta_timestamps

    from lerobot_policy_flowdit.run import load_policy

    policy, pre, post = load_policy(str(checkpoint), closed_loop=False)
    policy.config.use_feature_cache = policy.config.use_frame_cache = False  # windows come from the dataset here
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    dataset = LeRobotDataset(repo_id, root=root, episodes=episodes,
                             delta_timestamps=resolve_delta_timestamps(policy.config, meta))
    return action_accuracy(policy, pre, post, dataset)[0]


def train_scene_sr(checkpoint: Path, kind: str, name: str, out: Path, tasks_per_category: int, device: str) -> dict[str, float]:
    """lerobot-eval on the G1 train split: FlowDiT in closed loop, a baseline with the env flags it trained with."""
    from lerobot_policy_flowdit.report import EvalRun, baseline_env, evaluate

    if kind == "flowdit":
        run = EvalRun(f"fit_{name}_train_closed", checkpoint, split="train", policy_args={"closed_loop": True})
    else:
        run = EvalRun(f"fit_{name}_train", checkpoint, split="train", env_args=baseline_env(checkpoint))
    return evaluate(run, out, tasks_per_category, None, device)


def fit_row(checkpoint: Path, name: str, out: Path, episodes: int, tasks_per_category: int, device: str) -> dict:
    from lerobot.datasets import LeRobotDataset

    repo_id, root, trained = training_data(checkpoint)
    chosen, kind = trained[:episodes], policy_type(checkpoint)
    if kind == "flowdit":
        stats = flowdit_teacher_forced(checkpoint, repo_id, root, chosen)
    else:
        stats = lerobot_teacher_forced(checkpoint, kind, LeRobotDataset(repo_id, root=root, episodes=chosen))
    row = {"policy": name, "type": kind, "checkpoint": str(checkpoint), "episodes": chosen, "teacher_forced": stats}
    if tasks_per_category > 0:
        row["train_scenes"] = train_scene_sr(checkpoint, kind, name, out, tasks_per_category, device)
    return row


def format_table(rows: list[dict]) -> str:
    names = schema.ACTION_NAMES
    lines = ["| policy | type | training episodes replayed | " + " | ".join(f"{n} corr / slope / MAE" for n in names)
             + " | train-scene SR (%) | DA (%) | collisions (%) | tasks |",
             "|---|---|---:|" + "---:|" * (len(names) + 4)]
    for r in rows:
        tf = r["teacher_forced"]
        cells = [f"{tf[n]['corr']:.2f} / {tf[n]['slope']:.2f} / {tf[n]['mae']:.3f}" for n in names]
        ev = r.get("train_scenes")
        sr = [f"{ev['SR']:.1f}", f"{ev['DA']:.1f}", f"{ev.get('collision_rate', float('nan')):.0f}", f"{ev['n_episodes']}"] \
            if ev else ["-"] * 4
        lines.append(f"| {r['policy']} | `{r['type']}` | {len(r['episodes'])} | " + " | ".join(cells + sr) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", type=Path, action="append", required=True,
                    help="a pretrained_model folder (repeat for several); NAME=PATH names its row")
    ap.add_argument("--episodes", type=int, default=10, help="training episodes replayed teacher-forced")
    ap.add_argument("--tasks-per-category", type=int, default=16, help="train-split tasks per category (0: skip)")
    ap.add_argument("--out", type=Path, default=Path("outputs/fit_check"))
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args(argv)
    if a.episodes < 1:
        raise SystemExit("--episodes must be at least 1")
    a.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for spec in a.policy:
        name, _, path = str(spec).rpartition("=")
        checkpoint = Path(path).resolve()
        if not (checkpoint / "config.json").exists():
            raise SystemExit(f"{checkpoint} is not a saved policy (no config.json): pass the pretrained_model folder")
        rows.append(fit_row(checkpoint, name or policy_type(checkpoint), a.out, a.episodes, a.tasks_per_category, a.device))
        (a.out / "fit_check.json").write_text(json.dumps(rows, indent=1))
        (a.out / "fit_check.md").write_text(format_table(rows))
    print((a.out / "fit_check.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
