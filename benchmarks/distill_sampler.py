"""Few-step FlowDiT: distil a trained checkpoint's DDIM sampler into 1 and 2 steps, and compare SR / DA with it.

    python benchmarks/distill_sampler.py --teacher outputs/curve/runs/g1_450/48000/checkpoints/last/pretrained_model \\
        --dataset data/g1_450 --out outputs/curve --steps 2000 [--sampler-steps 1,2] [--precisions float32,int8] \\
        [-- --policy.optimizer_lr=1e-4]

Each student is a `lerobot-train` run from the teacher (lerobot_flowdit/distill.py) on the dataset's train
split, evaluated like a learning-curve point: lerobot-eval on all G1 val and test tasks with expert
references, open and closed loop, fp32. The teacher's evaluations carry the learning curve's names, so with
the curve's `--out` they are reused, not redone. `--precisions` evaluates each student again with its DiT in
those inference precisions (`--policy.inference_dtype`). Resumable; writes `distill.json` and `distill.md`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from benchmarks.learning_curve import MODES, Study, _train_args, eval_checkpoint, train_to


def _table(rows: list[dict]) -> str:
    teacher = {key: row["eval"][key]["g1/all"] for row in rows if row["sampler_steps"] == rows[0]["sampler_steps"]
               for key in row["eval"]}
    lines = ["| sampler | distillation steps | split | mode | SR (%) | SR vs teacher | DA (%) | ATE (m) | collisions (%) |",
             "|---|---:|---|---|---:|---:|---:|---:|---:|"]
    for row in rows:
        for key, suites in row["eval"].items():
            split, mode = key.split("/")
            total = suites["g1/all"]
            precision = "" if row.get("precision", "float32") == "float32" else f", DiT {row['precision']}"
            lines.append(f"| {row['sampler_steps']}-step DDIM{' (teacher)' if row['distill_steps'] == 0 else ''}{precision} | "
                         f"{row['distill_steps']} | {split} | {mode} | {total['SR']:.1f} | "
                         f"{total['SR'] - teacher[key]['SR']:+.1f} | {total['DA']:.1f} | {total['ATE_m']:.3f} | "
                         f"{total['collision_rate']:.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--teacher", type=Path, required=True, help="a trained FlowDiT pretrained_model folder")
    ap.add_argument("--dataset", type=Path, required=True, help="the G1 sim dataset to distil on (its train split)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=2000, help="distillation steps per student")
    ap.add_argument("--sampler-steps", default="1,2", help="the students' DDIM steps")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--parallel-evals", type=int, default=2)
    ap.add_argument("--precisions", default="float32", help="inference_dtype of the students' evaluations, comma list")
    ap.add_argument("train_args", nargs="*", help="extra lerobot-train flags after --")
    a = ap.parse_args(argv)
    out, teacher, dataset = a.out.resolve(), a.teacher.resolve(), a.dataset.resolve()
    out.mkdir(parents=True, exist_ok=True)
    study = Study(out, a.batch_size, min(1000, a.steps), tuple(a.train_args), a.device, max(1, a.parallel_evals))
    config = json.loads((teacher / "config.json").read_text())
    trained = json.loads((teacher / "train_config.json").read_text())
    name = f"{Path(trained['dataset']['root']).name}_{trained['steps']}"  # learning_curve.py's name for it
    rows = [{"sampler_steps": config["num_inference_steps"], "distill_steps": 0, "checkpoint": str(teacher),
             "eval": eval_checkpoint(study, name, teacher, MODES)}]
    saved = out / "distill.json"  # an earlier invocation's students stay in the table unless redone now
    if saved.exists() and json.loads(saved.read_text())["teacher"] == str(teacher):
        rows += json.loads(saved.read_text())["rows"][1:]
    base = _train_args(dataset, config["vision_backbone"], config["text_encoder"])
    for n in sorted(int(s) for s in a.sampler_steps.split(",") if s):
        run = out / "distill" / f"{name}_{n}step_{a.steps}"
        flags = [f"--policy.distill_teacher={teacher}", f"--policy.num_inference_steps={n}",
                 "--policy.prediction_type=sample", "--policy.timestep_spacing=trailing"]
        ckpt = train_to(study, run, a.steps, [*base, *flags], out / "logs" / f"train_{run.name}.log",
                        start=(f"--policy.path={teacher}",))
        for precision in (p for p in a.precisions.split(",") if p):
            suffix = "" if precision == "float32" else f"_{precision}"
            rows = [r for r in rows if (r["sampler_steps"], r["distill_steps"], r.get("precision", "float32")) != (n, a.steps, precision)]
            rows.append({"sampler_steps": n, "distill_steps": a.steps, "checkpoint": str(ckpt), "precision": precision,
                         "eval": eval_checkpoint(study, f"{run.name}{suffix}", ckpt, MODES,
                                                 policy_args={"inference_dtype": precision})})
        rows[1:] = sorted(rows[1:], key=lambda r: (r["sampler_steps"], r["distill_steps"], r.get("precision", "float32")))
        saved.write_text(json.dumps({"teacher": str(teacher), "rows": rows}, indent=2))
        (out / "distill.md").write_text(_table(rows) + "\n")
    print(_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
