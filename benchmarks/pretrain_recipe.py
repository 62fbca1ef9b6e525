"""The paper's training recipe, measured: pretrain on a RECON-layout corpus, fine-tune on G1, against scratch.

    python benchmarks/pretrain_recipe.py --out outputs/recipe [--corpus-episodes 120] [--pretrain-steps 2400] \\
        [--steps 1600] [--g1-episodes 162,81,41] [--modes closed] [--axis-splits val,test] [--axis-modes closed] [--parallel-evals 2] \\
        [--stage1-references] [--scratch-only]

Every step runs LeRobot's and this package's own entry points, as a user with the real release would:
1. `sim_recon` simulates the corpus (the `wheeled` base, scene seeds no G1 split uses, exploration legs) as
   RECON HDF5 files, and `convert_recon` turns it into a LeRobotDataset with the wheeled base's limits;
2. `build_sim --recipe g1_sim` writes the paper's 162 G1 training episodes (80% with drift pushes and the
   expert's corrections, as in the demo);
3. `lerobot-train` pretrains FlowDiT on the corpus, then trains each G1 policy for the same `--steps`:
   from scratch, and from the pretrained checkpoint (`--policy.pretrained_path`), on the first 162, 81 and
   41 training episodes;
4. `lerobot-eval` runs the pretrained model zero-shot and the 162-episode pair on all G1 val and test tasks,
   and the smaller fine-tunes on `--axis-splits`, with the expert's rehearsals as references;
5. with `--stage1-references`, Stage I (offline defaults, first frame and instruction only) imagines a
   reference for every val and test task, and the 162-episode pair runs end to end on those.

The encoders are the demo's small random DINOv2 / CLIP-text architectures (offline: no weights), the DiT
the `small` preset with the 1-step sampler trained directly (`prediction_type=sample`); every policy uses the
same settings, so the differences are the pretraining's. Resumable: a finished step is never redone.
Writes `recipe.json` (every figure) and `recipe.md` (the two tables).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from benchmarks.learning_curve import MODES, SPLITS, Study, eval_checkpoint, split_by_reference, stage1_references, train_to
from lerobot_policy_flowdit.demo import train_losses
from lerobot_policy_flowdit.subprocs import run_logged, say

# the settings every policy here trains with: the demo's CPU recipe, with the 1-step directly trained sampler
POLICY = {"model_preset": "small", "flow_image_size": 64, "closed_loop": True, "progress_features": "thumbnail",
          "prediction_type": "sample", "num_inference_steps": 1, "timestep_spacing": "trailing",
          "optimizer_lr": 3e-4, "use_feature_cache": True, "use_frame_cache": True, "use_amp": False}


def policy_flags(vision: str, text: str) -> list[str]:
    settings = {**POLICY, "vision_backbone": vision, "text_encoder": text}
    return [f"--policy.{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in settings.items()]


def make_corpus(out: Path, episodes: int, workers: int) -> dict[str, Any]:
    """The simulated RECON corpus as HDF5 files and as a LeRobotDataset; its figures (built once)."""
    import h5py

    from actionnav.datasets.convert_recon import IMAGES
    from actionnav.envs.embodiments import get_embodiment

    summary_file = out / "corpus.json"
    if summary_file.exists():
        return json.loads(summary_file.read_text())
    hdf5, dataset = out / "recon_hdf5", out / "recon"
    say(f"corpus: {episodes} wheeled exploration runs -> {hdf5}")
    run_logged([sys.executable, "-m", "actionnav.datasets.sim_recon", "--out", str(hdf5), "--episodes", str(episodes),
                "--workers", str(workers)], out / "logs" / "sim_recon.log")
    built = json.loads((hdf5 / "sim_recon_summary.json").read_text())  # this invocation's runs (a resume: fewer)
    with_files = sorted(hdf5.glob("*.hdf5"))
    samples = 0
    for path in with_files:
        with h5py.File(path, "r") as f:
            samples += len(f[IMAGES])
    wheeled = get_embodiment("wheeled")
    say(f"corpus: convert_recon -> {dataset}")
    seconds = run_logged([sys.executable, "-m", "actionnav.datasets.convert_recon", "--src", str(hdf5), "--out",
                          str(dataset), "--workers", str(workers), "--vx-max", str(wheeled.vx_max),
                          "--omega-max", str(wheeled.omega_max)], out / "logs" / "convert_recon.log")
    info = json.loads((dataset / "meta" / "info.json").read_text())
    # the largest process so far among this script's children and theirs: the corpus build or the conversion
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    summary = {"runs": len(with_files), "samples": samples, "rate_hz": built["rate_hz"],
               "hdf5_mb": round(sum(f.stat().st_size for f in with_files) / 2**20, 1),
               "build_s_per_run": round(built["this_run_s"] / max(1, built["this_run_files"]), 2),
               "build_peak_rss_mb": built["peak_rss_mb"], "failed": built["failed"],
               "episodes": info["total_episodes"], "frames": info["total_frames"], "fps": info["fps"],
               "convert_s": round(seconds, 1), "peak_rss_mb_build_or_convert": round(peak, 1)}
    summary_file.write_text(json.dumps(summary, indent=1))
    return summary


def make_g1(out: Path, workers: int, gap_fraction: float = 0.0) -> tuple[Path, list[int]]:
    """The paper's G1 sim training episodes (recipe g1_sim) and their indices; with `gap_fraction`, the same
    build with that share of its training references gapped (`g1_sim_gap`). Built once."""
    from actionnav import schema

    data = out / ("g1_sim_gap" if gap_fraction else "g1_sim")
    if not (data / schema.SIDECAR_FILE).exists():
        gap = ["--gap-fraction", str(gap_fraction)] if gap_fraction else []
        say(f"G1: build_sim --recipe g1_sim {' '.join(gap)} -> {data}")
        run_logged([sys.executable, "-m", "actionnav.datasets.build_sim", "--out", str(data), "--recipe", "g1_sim",
                    "--perturb-fraction", "0.8", *gap, "--workers", str(workers), "--repo-id", g1_repo_id(data)],
                   out / "logs" / f"build_sim{'_gap' if gap_fraction else ''}.log")
    return data, json.loads((data / schema.SIDECAR_FILE).read_text())["splits"]["train"]


def g1_repo_id(data: Path) -> str:
    """The repo id a recipe G1 build is written and trained with."""
    return f"local/recipe_{data.name}"


def _table(policies: dict[str, dict]) -> str:
    lines = ["| policy | G1 episodes | split | mode | SR (%) | DA (%) | ATE (m) | per category SR (%) |",
             "|---|---:|---|---|---:|---:|---:|---|"]
    for row in policies.values():
        for key, suites in row["eval"].items():
            split, mode = key.split("/")
            total = suites["g1/all"]
            cats = ", ".join(f"{k.split('/')[1]} {v['SR']:.0f}" for k, v in suites.items() if not k.endswith("/all"))
            lines.append(f"| {row['label']} | {row['g1_episodes']} | {split} | {mode} | {total['SR']:.1f} | "
                         f"{total['DA']:.1f} | {total['ATE_m']:.3f} | {cats} |")
    return "\n".join(lines)


def _axis_table(policies: dict[str, dict], sizes: list[int]) -> str:
    found = {k for row in policies.values() if row["g1_episodes"] for k in row["eval"]}
    keys = [f"{split}/{mode}" for split in SPLITS for mode in MODES if f"{split}/{mode}" in found]
    lines = ["| G1 episodes | " + " | ".join(f"scratch {k} | pretrained + fine-tuned {k}" for k in keys) + " |",
             "|---:|" + "---:|" * (2 * len(keys))]
    for n in sizes:
        cells = []
        for key in keys:
            for kind in ("scratch", "finetune"):
                ev = policies.get(f"{kind}_{n}", {}).get("eval", {}).get(key)
                cells.append(f"{ev['g1/all']['SR']:.1f}" if ev else "-")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


LOG_EVERY = 100  # train_to's --log_freq
LOSS_AT = (100, 200, 400, 800, 1600)  # steps the loss table shows


def _loss_table(out: Path, names: list[str]) -> str:
    lines = ["| run | " + " | ".join(f"step {s}" for s in LOSS_AT) + " |", "|---|" + "---:|" * len(LOSS_AT)]
    for name in names:
        log = out / "logs" / f"train_{name}.log"
        losses = train_losses(log) if log.is_file() else []
        cells = [f"{losses[s // LOG_EVERY - 1]:.3f}" if len(losses) >= s // LOG_EVERY else "-" for s in LOSS_AT]
        if losses:
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def tables(results: dict[str, Any], sizes: list[int], out: Path) -> str:
    """The corpus figures, the three-policy table, the data axis and the training losses, as markdown."""
    c = results.get("corpus")
    corpus = (f"Corpus: {c['runs']} runs, {c['samples']} samples at {c['rate_hz']:g} Hz ({c['hdf5_mb']} MB of HDF5), "
              f"{c['episodes']} episodes and {c['frames']} frames at {c['fps']} fps after conversion; "
              f"{c['build_s_per_run']} s per run to simulate, {c['convert_s']:.0f} s to convert, "
              f"peak RSS {c['peak_rss_mb_build_or_convert']:.0f} MB.") if c else "No corpus (`--scratch-only`)."
    runs = ["pretrain", *(name for name in results["policies"] if name != "pretrain_only")]
    e2e = _e2e_table(results["end_to_end"]) if "end_to_end" in results else ""
    return (f"{corpus}\n\n{_table(results['policies'])}\n\nData axis, SR (%):\n\n"
            f"{_axis_table(results['policies'], sizes)}\n\nTraining loss (lerobot-train's log):\n\n"
            f"{_loss_table(out, runs)}\n" + (f"\nEnd to end, on Stage I's references:\n\n{e2e}\n" if e2e else ""))


def _e2e_table(e2e: dict[str, Any]) -> str:
    lines = ["| policy | G1 episodes | split | mode | Stage I passed | references reaching the goal (sim, after the loop) "
             "| SR (%) | successes where the reference reaches the goal | where it does not |",
             "|---|---:|---|---|---:|---:|---:|---:|---:|"]
    for row in e2e["policies"].values():
        for key, suites in row["eval"].items():
            split, mode = key.split("/")
            st, by = e2e["stage1"][split], row["by_reference"][key]
            lines.append(f"| {row['label']} | {row['g1_episodes']} | {split} | {mode} | {st['passed']} / {st['tasks']} | "
                         f"{st['reach_goal_in_sim']} / {st['tasks']} | {suites['g1/all']['SR']:.1f} | "
                         f"{by['reaching'][0]} / {by['reaching'][1]} | {by['missing'][0]} / {by['missing'][1]} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--corpus-episodes", type=int, default=120, help="simulated RECON runs")
    ap.add_argument("--pretrain-steps", type=int, default=2400)
    ap.add_argument("--steps", type=int, default=1600, help="G1 training steps of every policy (scratch or fine-tune)")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--g1-episodes", default="162,81,41", help="G1 training episodes of the data axis; the first "
                    "is the three-policy table's")
    ap.add_argument("--modes", default="closed", help="execution modes: closed, open or both")
    ap.add_argument("--axis-splits", default="val,test", help="splits the smaller fine-tunes are evaluated on")
    ap.add_argument("--axis-modes", default="closed", help="execution modes of the smaller fine-tunes (of --modes)")
    ap.add_argument("--workers", type=int, default=2, help="processes for the corpus and the G1 build")
    ap.add_argument("--parallel-evals", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--stage1-references", action="store_true",
                    help="also run the full-data pair end to end: on Stage I's imagined references of every val and test task")
    ap.add_argument("--scratch-only", action="store_true", help="only the scratch policies: no corpus, no pretraining "
                    "(the G1 side of the study, and with --stage1-references its end-to-end row, in a fraction of the time)")
    ap.add_argument("--report", action="store_true", help="only print the tables of an earlier run's recipe.json")
    a = ap.parse_args(argv)
    modes = tuple(m for m in a.modes.split(",") if m)
    axis_splits = tuple(s for s in a.axis_splits.split(",") if s)
    axis_modes = tuple(m for m in a.axis_modes.split(",") if m)
    try:
        sizes = [int(n) for n in a.g1_episodes.split(",") if n]
    except ValueError:
        ap.error(f"--g1-episodes {a.g1_episodes!r}: give episode counts such as 162,81,41")
    if set(modes) - set(MODES) or set(axis_splits) - set(SPLITS) or not modes:
        ap.error(f"--modes {a.modes!r} / --axis-splits {a.axis_splits!r}: choose from {MODES} / {SPLITS}")
    if set(axis_modes) - set(modes):
        ap.error(f"--axis-modes {a.axis_modes!r}: choose from --modes {modes}")
    if not sizes or min(sizes) < 1:
        ap.error(f"--g1-episodes {a.g1_episodes!r}: give positive episode counts")

    out = a.out.resolve()
    if a.report:
        if not (out / "recipe.json").is_file():
            ap.error(f"{out} has no recipe.json: run the study first (without --report)")
        results = json.loads((out / "recipe.json").read_text())
        print(tables(results, sorted({r["g1_episodes"] for r in results["policies"].values() if r["g1_episodes"]},
                                     reverse=True), out))
        return 0

    from lerobot_flowdit.tiny_backbones import save_tiny_backbones

    (out / "logs").mkdir(parents=True, exist_ok=True)
    study = Study(out, a.batch_size, max(a.steps, a.pretrain_steps), (), a.device, max(1, a.parallel_evals))
    vision, text = save_tiny_backbones(out / "backbones")
    flags = policy_flags(vision, text)
    results: dict[str, Any] = {"settings": {**POLICY, "steps": a.steps, "pretrain_steps": a.pretrain_steps,
                                            "batch_size": a.batch_size}}
    if not a.scratch_only:
        results["corpus"] = make_corpus(out, a.corpus_episodes, a.workers)
    g1, train_episodes = make_g1(out, a.workers)
    if max(sizes) > len(train_episodes):
        ap.error(f"--g1-episodes {a.g1_episodes!r}: the G1 recipe has {len(train_episodes)} training episodes")

    def save() -> None:
        (out / "recipe.json").write_text(json.dumps(results, indent=1))
        (out / "recipe.md").write_text(tables(results, sizes, out))

    pre = None if a.scratch_only else train_to(
        study, out / "runs" / "pretrain", a.pretrain_steps,
        ["--dataset.repo_id=local/recon", f"--dataset.root={out / 'recon'}", *flags], out / "logs" / "train_pretrain.log")
    policies = results["policies"] = {}

    def run(name: str, label: str, n: int, ckpt: Path, splits: tuple[str, ...], run_modes: tuple[str, ...]) -> None:
        policies[name] = {"label": label, "g1_episodes": n, "checkpoint": str(ckpt),
                          "eval": eval_checkpoint(study, name, ckpt, run_modes, splits=splits) if run_modes else {}}
        save()

    def g1_policy(kind: str, n: int) -> Path:
        start = [f"--policy.pretrained_path={pre}"] if kind == "finetune" else []
        return train_to(study, out / "runs" / f"{kind}_{n}", a.steps,
                        [f"--dataset.repo_id={g1_repo_id(g1)}", f"--dataset.root={g1}",
                         f"--dataset.episodes={json.dumps(train_episodes[:n])}", *flags, *start],
                        out / "logs" / f"train_{kind}_{n}.log")

    labels = {"scratch": "scratch on G1", **({} if a.scratch_only else {"finetune": "pretrained, then fine-tuned on G1"})}
    # most telling first: the full-data pair, then the fine-tune on half the data, then the rest
    order = [("scratch", sizes[0]), ("finetune", sizes[0]), *(("finetune", n) for n in sizes[1:2]), ("zero-shot", 0),
             *(("scratch", n) for n in sizes[1:2]), *((k, n) for n in sizes[2:] for k in labels)]
    for kind, n in order:
        if a.scratch_only and kind != "scratch":
            continue
        if kind == "zero-shot":
            run("pretrain_only", "pretrained only (zero-shot on G1)", 0, pre, SPLITS, modes)
        else:
            full = n == sizes[0]
            run(f"{kind}_{n}", labels[kind], n, g1_policy(kind, n), SPLITS if full else axis_splits,
                modes if full else axis_modes)
    if a.stage1_references:  # instruction in, velocities out: Stage I imagines each task's reference from I_0
        refs, stats = stage1_references(study)
        results["end_to_end"] = {"stage1": stats, "policies": {}}
        for kind in labels:
            name = f"{kind}_{sizes[0]}"
            e2e = f"{name}_stage1"
            results["end_to_end"]["policies"][name] = {
                "label": labels[kind], "g1_episodes": sizes[0],
                "eval": eval_checkpoint(study, e2e, Path(policies[name]["checkpoint"]), modes, references=refs),
                "by_reference": split_by_reference(study, e2e, stats, modes)}
            save()
    print((out / "recipe.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
