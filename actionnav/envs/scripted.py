"""Scripted rollouts through the same vector envs and metrics as lerobot-eval: expert replay, random.

    python -m actionnav.envs.scripted --embodiment g1 --split val --policy expert --batch-size 1
    python -m actionnav.envs.scripted --embodiment g1 --split val --policy random

These bound what the env can measure: replaying the expert must succeed, acting randomly must not.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.envs.utils import NEW_ROLLOUT_OPTION, close_envs

from actionnav.envs.configuration import ActionNavEnvConfig
from actionnav.envs.expert import run_expert
from actionnav.envs.metrics import aggregate
from actionnav.envs.report import format_table


def rollout_vector_env(env: Any, policy: str, task: Any, seed: int) -> list[dict[str, Any]]:
    """One batched episode; returns each sub-env's terminal info (metrics included)."""
    n = env.num_envs
    obs, _ = env.reset(seed=[seed + i for i in range(n)], options={NEW_ROLLOUT_OPTION: True})
    commands = run_expert(task).commands if policy == "expert" else None
    rng = np.random.default_rng(seed)
    max_steps = int(env.call("_max_episode_steps")[0])
    done = np.zeros(n, dtype=bool)
    finals: list[dict[str, Any] | None] = [None] * n
    for t in range(max_steps):
        if policy == "expert":
            a = commands[t] if t < len(commands) else np.zeros(3)
            action = np.repeat(a[None].astype(np.float32), n, axis=0)
        else:
            action = rng.uniform(-1.0, 1.0, size=(n, 3)).astype(np.float32)
        obs, _, term, trunc, info = env.step(action)
        ended = (term | trunc) & ~done
        for i in np.nonzero(ended)[0]:
            finals[i] = {k: _item(v, i) for k, v in info.items() if not k.startswith("_") and k != "final_info"}
        done |= term | trunc
        if done.all():
            break
    return [f for f in finals if f is not None]


def _item(v: Any, i: int) -> Any:
    v = v[i] if isinstance(v, np.ndarray) else v
    return v.item() if isinstance(v, np.generic) else v


def evaluate(cfg: ActionNavEnvConfig, policy: str, batch_size: int = 1, use_async: bool = False, seed: int = 0) -> dict[str, Any]:
    """Run `policy` ("expert" | "random") once per task of every suite; returns records + aggregate."""
    tasks = cfg.tasks_by_suite()
    envs = cfg.create_envs(batch_size, use_async)
    records: list[dict[str, Any]] = []
    try:
        for suite, by_idx in envs.items():
            for idx, env in by_idx.items():
                task = tasks[suite][idx]
                for r in rollout_vector_env(env, policy, task, seed):
                    records.append({"task_id": task.task_id, "suite": suite, "embodiment": cfg.embodiment, **r,
                                    "success": float(r["is_success"])})
                env.close()
    finally:
        close_envs(envs)
    return {"policy": policy, "records": records, "per_suite": aggregate(records)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="expert-replay / random rollouts through the actionnav vector envs")
    ap.add_argument("--embodiment", default="g1")
    ap.add_argument("--split", default="val")
    ap.add_argument("--suite", default="all")
    ap.add_argument("--policy", default="expert", choices=["expert", "random"])
    ap.add_argument("--batch-size", type=int, default=1)
    ap.add_argument("--async-envs", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the result JSON here")
    a = ap.parse_args(argv)
    cfg = ActionNavEnvConfig(embodiment=a.embodiment, split=a.split, suite=a.suite)
    t0 = time.time()
    result = evaluate(cfg, a.policy, a.batch_size, a.async_envs, a.seed)
    print(format_table(result))
    print(f"{len(result['records'])} episodes in {time.time() - t0:.0f}s")
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
