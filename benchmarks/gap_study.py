"""Stage II under reference gaps at the paper's G1 budget: trained on identical or on gapped references.

    python benchmarks/gap_study.py --out outputs/gap_study [--recipe-out outputs/recipe] [--gap-fraction 0.5] \\
        [--gaps none,appearance,speed,offset,camera,all] [--splits val,test] [--modes closed,replay] \\
        [--policies identical,gapped] [--parallel-evals 2]

Both policies are the pretrain recipe's scratch G1 configuration (`benchmarks/pretrain_recipe.py`: the
demo's small random encoders, the `small` DiT, closed-loop training, 1600 steps of batch 8 on the 162
training episodes of `build_sim --recipe g1_sim`, 80% with drift pushes):
- `identical`: trained on references rendered like the world (the recipe's own `scratch_162`, reused from
  `--recipe-out` when it is there);
- `gapped`: the same build with `--gap-fraction`: that share of the training references is rendered with
  a look from the `train` set, a start shifted by 0.1-0.4 m and up to 12 deg, and a camera moved by up to
  12 cm and 12 deg (never the eval looks, never a speed change: docs/simulation.md).
Each is evaluated by `action-agent report --tables gaps` on all 50 G1 tasks of every split in `--splits`
under every gap: FlowDiT closed and open loop, and the blind replay of the reference's commands. Resumable
(finished builds, trainings and evaluations are reused); writes `gap_study.json` and `gap_study.md`, keeping
the rows of policies an earlier run measured.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from benchmarks.learning_curve import ALL_TASKS, Study, train_to
from benchmarks.pretrain_recipe import g1_repo_id, make_g1, policy_flags
from lerobot_policy_flowdit.report import GAP_POLICIES, format_gap_table, run_report

POLICIES = ("identical", "gapped")
G1_EPISODES = 162


def train_policy(study: Study, run: Path, data: Path, episodes: list[int], flags: list[str], steps: int) -> Path:
    return train_to(study, run, steps, [f"--dataset.repo_id={g1_repo_id(data)}", f"--dataset.root={data}",
                                        f"--dataset.episodes={json.dumps(episodes[:G1_EPISODES])}", *flags],
                    run.parent.parent / "logs" / f"train_{run.name}.log")


def tables(results: dict[str, Any]) -> str:
    lines = [f"# Reference gaps, {G1_EPISODES} G1 episodes, SR (%) on all G1 tasks of each split\n"]
    for name, rows in results["policies"].items():
        lines += [f"## FlowDiT trained on {name} references ({results['labels'][name]})\n", *format_gap_table(rows), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--recipe-out", type=Path, default=Path("outputs/recipe"),
                    help="the pretrain recipe's folder: its G1 build and scratch checkpoint are reused or made there")
    ap.add_argument("--gap-fraction", type=float, default=0.5)
    ap.add_argument("--steps", type=int, default=1600)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--gaps", default="none,appearance,speed,offset,camera,all")
    ap.add_argument("--splits", default="val,test")
    ap.add_argument("--modes", default="closed,replay", help=f"rows per policy, of {GAP_POLICIES}")
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--parallel-evals", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args(argv)
    split = lambda s: tuple(x for x in s.split(",") if x)  # noqa: E731
    policies, modes = split(a.policies), split(a.modes)
    if not policies or set(policies) - set(POLICIES):
        ap.error(f"--policies {a.policies!r}: choose from {POLICIES}")
    if not modes or set(modes) - set(GAP_POLICIES):
        ap.error(f"--modes {a.modes!r}: choose from {GAP_POLICIES}")
    if not 0.0 < a.gap_fraction <= 1.0:
        ap.error(f"--gap-fraction {a.gap_fraction}: give a share in (0, 1]")

    from lerobot_flowdit.tiny_backbones import save_tiny_backbones

    out, recipe = a.out.resolve(), a.recipe_out.resolve()
    (out / "logs").mkdir(parents=True, exist_ok=True)
    study = Study(out, a.batch_size, a.steps, (), a.device, max(1, a.parallel_evals))
    flags = policy_flags(*save_tiny_backbones(recipe / "backbones"))
    earlier = json.loads((out / "gap_study.json").read_text()) if (out / "gap_study.json").is_file() else {}
    results: dict[str, Any] = {"settings": {"steps": a.steps, "batch_size": a.batch_size, "g1_episodes": G1_EPISODES,
                                            "gap_fraction": a.gap_fraction},  # a run of other --policies keeps its rows
                               "labels": earlier.get("labels", {}), "policies": earlier.get("policies", {})}
    for name in policies:
        if name == "identical":
            (data, episodes), run = make_g1(recipe, a.workers), recipe / "runs" / f"scratch_{G1_EPISODES}"
            results["labels"][name] = "the pretrain recipe's scratch_162"
        else:
            (data, episodes), run = make_g1(out, a.workers, a.gap_fraction), out / "runs" / f"gapped_{G1_EPISODES}"
            results["labels"][name] = f"--gap-fraction {a.gap_fraction}"
        ckpt = train_policy(study, run, data, episodes, flags, a.steps)
        report = run_report(ckpt, out / f"gaps_{name}", tasks_per_category=ALL_TASKS, baselines=(), embodiments=(),
                            tables=("gaps",), gaps=split(a.gaps), gap_splits=split(a.splits), gap_modes=modes,
                            device=a.device, parallel=study.parallel)
        results["policies"][name] = report["results"]["gaps"]
        (out / "gap_study.json").write_text(json.dumps(results, indent=1))
        (out / "gap_study.md").write_text(tables(results))
    print((out / "gap_study.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
