"""The CPU deploy preset against the study's configuration: SR at equal training budget, from lerobot-eval.

    python benchmarks/deploy_preset.py --study outputs/demo/train/checkpoints/last/pretrained_model \\
        --out outputs/deploy [--modes closed,open] [--variant live_dinov2=use_obs_vision:true] [--parallel-evals 2]

`--study` is a trained FlowDiT checkpoint (the configuration the studies train). The deploy preset is
trained from the study's own saved `train_config.json` (same dataset episodes, steps, batch size,
learning-rate schedule, seed and encoders) with only the inference fields of `configs/deploy_cpu.json`
changed: its image size, 1-step sampler (`prediction_type=sample`, `trailing`), int8 DiT and vision
encoder, and no encoder on the live frame (`use_obs_vision=false`). The encoders stay the study's own (offline, random weights here), so the SR difference is the
preset's, not a backbone's: `bench_flowdit.py --rows deploy-closed` times it with the DINOv2-small
architecture the recipe downloads. Both checkpoints are evaluated on all G1 val and test tasks with
expert rehearsals as references, each as it is configured to run. A `--variant NAME=FIELD:VALUE,...` is
the deploy preset with those policy fields changed, trained and evaluated the same way. Resumable; writes
`deploy.json` and `deploy.md`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from benchmarks.bench_flowdit import DEPLOY_RECIPE, deploy_settings
from benchmarks.learning_curve import MODES, Study, eval_checkpoint, train_to


def parse_variant(text: str) -> tuple[str, dict]:
    """'NAME=FIELD:VALUE,...' -> (NAME, {FIELD: VALUE}), values read as JSON where they parse (true, 98)."""
    name, _, fields = text.partition("=")
    pairs = [f.split(":", 1) for f in fields.split(",") if f]
    if not name.isidentifier() or not pairs or any(len(p) != 2 or not p[0] for p in pairs):
        raise ValueError(f"--variant {text!r}: write NAME=FIELD:VALUE[,FIELD:VALUE...], e.g. live_dinov2=use_obs_vision:true")

    def value(v: str):
        try:
            return json.loads(v)
        except json.JSONDecodeError:
            return v

    return name, {k: value(v) for k, v in pairs}


def deploy_train_args(study: Path, overrides: dict | None = None) -> tuple[list[str], int]:
    """lerobot-train flags that retrain the study's run with the deploy preset's inference fields (and
    `overrides`), and its steps."""
    preset, settings = deploy_settings("cpu")
    settings = {**settings, **(overrides or {})}
    saved = json.loads((study / "train_config.json").read_text())
    if saved["policy"]["model_preset"] != preset:
        raise ValueError(f"the study at {study} uses model_preset={saved['policy']['model_preset']!r} and "
                         f"{DEPLOY_RECIPE.name} {preset!r}: at equal budget they must share the DiT")
    flags = [f"--config_path={study / 'train_config.json'}", "--job_name=deploy",
             *(f"--policy.{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in settings.items())]
    return flags, int(saved["steps"])


def _table(rows: dict[str, dict]) -> str:
    lines = ["| configuration | split | mode | SR (%) | SR vs study | DA (%) | ATE (m) | episodes |",
             "|---|---|---|---:|---:|---:|---:|---:|"]
    study = rows["study"]["eval"]
    for row in rows.values():
        for key, suites in row["eval"].items():
            split, mode = key.split("/")
            total, ref = suites["g1/all"], study[key]["g1/all"]
            lines.append(f"| {row['label']} | {split} | {mode} | {total['SR']:.1f} | {total['SR'] - ref['SR']:+.1f} | "
                         f"{total['DA']:.1f} | {total['ATE_m']:.3f} | {total['n_episodes']} |")
    return "\n".join(lines)


def _label(config: dict) -> str:
    live = "DINOv2 + flow CNN" if config["use_obs_vision"] else "flow CNN + thumbnails"
    return (f"{config['model_preset']} DiT, vision at {config['image_size']} px ({config['encoder_dtype']}), "
            f"{config['num_inference_steps']}-step sampler, DiT {config['inference_dtype']}, live frame: {live}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--study", type=Path, required=True, help="the study's trained FlowDiT pretrained_model folder")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--modes", default="closed", help="execution modes to evaluate: closed, open or both")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--parallel-evals", type=int, default=2)
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=FIELD:VALUE,...",
                    help="also train and evaluate the deploy preset with these policy fields changed")
    a = ap.parse_args(argv)
    try:
        variants = dict(parse_variant(v) for v in a.variant)
    except ValueError as err:
        ap.error(str(err))
    modes = tuple(m for m in a.modes.split(",") if m)
    if set(modes) - set(MODES):
        ap.error(f"--modes {a.modes!r}: choose from {', '.join(MODES)}")
    out, study_ckpt = a.out.resolve(), a.study.resolve()
    if not (study_ckpt / "train_config.json").is_file():
        ap.error(f"{study_ckpt} has no train_config.json; pass a lerobot-train checkpoint's pretrained_model folder")
    out.mkdir(parents=True, exist_ok=True)
    _, steps = deploy_train_args(study_ckpt)
    study = Study(out, json.loads((study_ckpt / "train_config.json").read_text())["batch_size"], steps, (),
                  a.device, max(1, a.parallel_evals))
    rows = {"study": {"label": f"study: {_label(json.loads((study_ckpt / 'config.json').read_text()))}",
                      "checkpoint": str(study_ckpt), "eval": eval_checkpoint(study, "study", study_ckpt, modes)}}
    for name, overrides in {"deploy": {}, **variants}.items():
        flags, _ = deploy_train_args(study_ckpt, overrides)
        ckpt = train_to(study, out / "runs" / name, steps, flags, out / "logs" / f"train_{name}.log", start=())
        changed = "".join(f", {k}={v}" for k, v in overrides.items())
        label = f"deploy preset{changed}: {_label(json.loads((ckpt / 'config.json').read_text()))}"
        rows[name] = {"label": label, "checkpoint": str(ckpt), "eval": eval_checkpoint(study, name, ckpt, modes)}
        (out / "deploy.json").write_text(json.dumps(rows, indent=2))
    table = _table(rows)
    (out / "deploy.md").write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
