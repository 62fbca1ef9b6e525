"""Write a scripted-policy checkpoint folder that `lerobot-eval --policy.path=...` loads."""

from __future__ import annotations

import argparse
from pathlib import Path

from lerobot.configs import FeatureType, PolicyFeature

from actionnav.nav_replay.configuration_nav_replay import MODES, NavReplayConfig
from actionnav.nav_replay.modeling_nav_replay import NavReplayPolicy
from actionnav.nav_replay.processor_nav_replay import (
    make_nav_replay_pre_post_processors,
)


def save_replay_checkpoint(out: Path, mode: str, seed: int = 0) -> Path:
    cfg = NavReplayConfig(mode=mode, seed=seed, device="cpu",
                          output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(3,))})
    NavReplayPolicy(cfg).save_pretrained(out)
    for pipeline in make_nav_replay_pre_post_processors(cfg):
        pipeline.save_pretrained(out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--mode", choices=MODES, default="expert")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(save_replay_checkpoint(args.out, args.mode, args.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
