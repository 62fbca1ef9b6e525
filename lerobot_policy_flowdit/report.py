"""`action-agent report`: the paper's results tables for one FlowDiT checkpoint, from lerobot-eval runs.

    action-agent report --policy outputs/demo/train/checkpoints/last/pretrained_model --out outputs/report

Every row is one `lerobot-eval` run on the `actionnav` env (per-episode metrics -> SR / ATE / DA):

1. open vs closed loop on the G1 validation split and on held-out test scenes,
2. the modality ablation from the same checkpoint (parts of c zeroed at inference),
3. LeRobot's own `diffusion` and `multi_task_dit`, trained with `lerobot-train` on the checkpoint's
   training data for the same steps and batch size (read from its `train_config.json`),
4. the per-embodiment table (humanoid, drone, wheeled): the one checkpoint, no retraining,
5. (`--tables ...,gaps`) the reference-gap table: open and closed loop and the blind replay of the
   reference's commands (`nav_replay expert`) under each `--env.reference_gap` (actionnav.envs.reference_gap),
6. (`--tables ...,mechanisms`) closed loop with its servo, progress tracker, registration pair or flow
   switched off, under the gaps of `--mechanism-gaps`.

Writes `report.md`, `report.json` and `report.png`; finished runs are reused on a rerun.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lerobot_policy_flowdit.subprocs import cores_each, entry_point, run_logged, say, thread_limit, train_resumable

METRICS = ("SR", "ATE_m", "DA")

# The paper's ablation rows (Table IV): which parts of c stay on.
ABLATION = {
    "Vision-only": ("DINOv2", dict(use_goal_flow=False, use_language=False)),
    "No flow": ("DINOv2+CLIP", dict(use_goal_flow=False)),
    "No language": ("DINOv2+Flow", dict(use_language=False)),
    "Full FlowDiT": ("All three", {}),
}


@dataclass(frozen=True)
class EvalRun:
    """One lerobot-eval run: a policy on one embodiment / split, with `--policy.*` overrides."""

    name: str
    policy: Path
    embodiment: str = "g1"
    split: str = "val"
    policy_args: dict[str, Any] = field(default_factory=dict)
    env_args: dict[str, Any] = field(default_factory=dict)

    def args(self, out: Path, tasks_per_category: int, reference_dataset: str | None, device: str) -> list[str]:
        args = [f"--policy.path={self.policy}", f"--policy.device={device}", "--env.type=actionnav",
                f"--env.embodiment={self.embodiment}", f"--env.split={self.split}",
                f"--env.task_ids={json.dumps(list(range(tasks_per_category)))}", f"--env.metrics_dir={out}",
                "--eval.n_episodes=1", "--eval.batch_size=1", f"--output_dir={out}"]
        for prefix, overrides in (("policy", self.policy_args), ("env", self.env_args)):
            args += [f"--{prefix}.{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in overrides.items()]
        gapped = self.env_args.get("reference_gap", "none") != "none"
        if reference_dataset and self.embodiment == "g1" and self.split == "val" and not gapped:
            args.append(f"--env.reference_dataset={reference_dataset}")
        return args


def evaluate(run: EvalRun, out: Path, tasks_per_category: int, reference_dataset: str | None,
             device: str) -> dict[str, float]:
    """SR / ATE / DA (and the rest of the suite summary) of one run; reuses a finished run's report."""
    from actionnav.envs.report import REPORT_FILE, write_report

    eval_dir = out / "evals" / run.name
    if not (eval_dir / REPORT_FILE).exists():
        say(f"lerobot-eval: {run.name}")
        run_logged([entry_point("lerobot-eval"), *run.args(eval_dir, tasks_per_category, reference_dataset, device)],
                   out / "logs" / f"eval_{run.name}.log")
    report = write_report(eval_dir)
    return report["per_suite"][f"{run.embodiment}/all"]


# What each closed-loop mechanism adds (one checkpoint, switched off at inference).
MECHANISMS = {
    "Full closed loop": ("full", {}),
    "Servo off": ("servo_off", {"servo_gain": 0.0}),
    "Tracker off (clock)": ("tracker_off", {"track_progress": False}),
    "Registration off": ("registration_off", {"use_registration": False}),
    "No flow": ("no_flow", {"use_goal_flow": False}),
}
TABLES = ("modes", "ablation", "baselines", "embodiments", "gaps", "mechanisms")
DEFAULT_TABLES = TABLES[:4]
GAP_POLICIES = ("open", "closed", "replay")  # FlowDiT open / closed loop, blind replay of the reference's commands
BASELINE_ENV = {"expose_pose": False}  # the env side of the zero state the baselines train with
BASELINE_ALIGNMENT = "thumbnail"  # the pixels-only tracker that aligns their reference cameras at eval


def baseline_window(flowdit: dict[str, Any]) -> tuple[int, ...]:
    """The reference frames ahead of "now" that FlowDiT reads (its positive `reference_offsets`)."""
    return tuple(int(k) for k in flowdit.get("reference_offsets", (0, 2, 4, 6, 8)) if int(k) > 0)


def baseline_env(checkpoint: Path) -> dict[str, Any]:
    """The env flags a trained baseline needs: no world pose, and the reference cameras it was trained with."""
    from actionnav.schema import ENV_REFERENCE_WINDOW_PREFIX

    features = json.loads((Path(checkpoint) / "config.json").read_text()).get("input_features", {})
    prefix = f"observation.images.{ENV_REFERENCE_WINDOW_PREFIX}"
    window = sorted(int(k[len(prefix):]) for k in features if k.startswith(prefix))
    if not window:
        return dict(BASELINE_ENV)
    return {**BASELINE_ENV, "reference_window": json.dumps(window), "reference_alignment": BASELINE_ALIGNMENT}


def train_baseline(kind: str, checkpoint: Path, out: Path, device: str, save_every: int = 2000) -> Path:
    """Train LeRobot's `diffusion` or `multi_task_dit` on the FlowDiT checkpoint's data, steps and batch size.

    Both see the same cameras as FlowDiT in closed loop (live and the time-aligned reference frame) and
    (multi_task_dit) the instruction, with FlowDiT's reference window as cameras (`datasets.baseline_view`).
    Both must read a state; they get a zero one (evaluate them with `baseline_env`), not the world pose, which is simulator truth and a shortcut in the
    training scenes. The settings are each policy's own where FlowDiT's data allows (`baseline_args`).
    A run is kept per kind, settings version and step count, so a checkpoint trained otherwise is never
    reused, and an interrupted run resumes from its last checkpoint (every `save_every` steps).
    """
    from actionnav.datasets.baseline_view import build_baseline_view
    from lerobot_flowdit.tiny_backbones import save_tiny_clip_vision

    if kind not in ("diffusion", "multi_task_dit"):
        raise ValueError(f"unknown baseline {kind!r}: use 'diffusion' or 'multi_task_dit'")

    train_cfg = json.loads((checkpoint / "train_config.json").read_text())
    steps = int(train_cfg["steps"])
    run_dir = out / "baselines" / f"{kind}_v{BASELINE_VERSION}_{steps}"
    ckpt = run_dir / "checkpoints" / f"{steps:06d}" / "pretrained_model"
    if (ckpt / "model.safetensors").exists():
        return ckpt
    flowdit = json.loads((checkpoint / "config.json").read_text())
    data = train_cfg["dataset"]
    window = baseline_window(flowdit)
    view = out / "baselines" / f"{Path(data['root']).name}_window{''.join(f'_{k}' for k in window)}"
    if not (view / "meta" / "info.json").exists():
        build_baseline_view(Path(data["root"]), view, window)
    common = [f"--dataset.repo_id={data['repo_id']}", f"--dataset.root={view}",
              f"--dataset.episodes={json.dumps(data['episodes'])}",
              f"--batch_size={train_cfg['batch_size']}", "--log_freq=50",
              "--num_workers=0", "--wandb.enable=false", "--policy.push_to_hub=false", f"--policy.device={device}"]
    local = Path(flowdit["text_encoder"]).exists()  # FlowDiT trained with local (offline) encoders
    vision = str(save_tiny_clip_vision(out / "backbones")) if local and kind == "multi_task_dit" else None
    specific = baseline_args(kind, flowdit, vision)
    return train_resumable(run_dir, steps, [*specific, *common], out / "logs" / f"train_{kind}_v{BASELINE_VERSION}_{steps}.log",
                           save_every, f"--policy.type={kind} (batch {train_cfg['batch_size']})")


# 2: two observation steps, DDIM for both, learning rates for an encoder trained from scratch;
# 3: FlowDiT's reference window as cameras
BASELINE_VERSION = 3


def baseline_args(kind: str, flowdit: dict[str, Any], local_vision: str | None = None) -> list[str]:
    """`lerobot-train` flags of a baseline, each setting its own policy's documented one unless FlowDiT's data
    or a fair comparison needs another:

    - LeRobot's default of two observation steps; FlowDiT's horizon of 8 and 10 denoising steps, sampled
      with DDIM (the scheduler both policies' docs pair with few inference steps), receding horizon
      (1 action per plan, as FlowDiT re-plans every step);
    - `diffusion`: ResNet-18 from scratch (no pretrained weights offline) with group norm, 96x96 inputs,
      its documented learning rate 1e-4;
    - `multi_task_dit`: CLIP vision and text at FlowDiT's width and depth. With local random encoders
      (`local_vision`) the vision tower is trained at the full 1e-4 (its default 0.1x of 2e-5 suits a
      pretrained CLIP and leaves a random one frozen in effect); with the real CLIP, its defaults.
    """
    common = ["--policy.n_obs_steps=2", "--policy.horizon=8", "--policy.n_action_steps=1",
              "--policy.num_inference_steps=10", "--policy.noise_scheduler_type=DDIM", "--policy.drop_n_last_frames=0"]
    if kind == "diffusion":
        return ["--policy.type=diffusion", "--policy.pretrained_backbone_weights=null", "--policy.use_group_norm=true",
                "--policy.resize_shape=[96,96]", "--policy.crop_ratio=1.0", "--policy.down_dims=[64,128,256]",
                "--policy.optimizer_lr=1e-4", *common]
    if kind == "multi_task_dit":
        text = flowdit["text_encoder"] if local_vision else "openai/clip-vit-base-patch16"
        lr = ["--policy.optimizer_lr=1e-4", "--policy.vision_encoder_lr_multiplier=1.0"] if local_vision else []
        return ["--policy.type=multi_task_dit", f"--policy.vision_encoder_name={local_vision or 'openai/clip-vit-base-patch16'}",
                f"--policy.text_encoder_name={text}", f"--policy.hidden_dim={flowdit['hidden_dim']}",
                f"--policy.num_layers={flowdit['n_layers']}", f"--policy.num_heads={flowdit['n_heads']}", *lr, *common]
    raise ValueError(f"unknown baseline {kind!r}: use 'diffusion' or 'multi_task_dit'")


def _row(name: str, result: dict[str, float], extra: str = "") -> str:
    cells = f"{result['SR']:.1f} | {result['ATE_m']:.3f} | {result['DA']:.1f} | {result['n_episodes']}"
    return f"| {name} |{' ' + extra + ' |' if extra else ''} {cells} |"


def gap_rows(policy: Path, out: Path, ev, gaps: tuple[str, ...], splits: tuple[str, ...],
             baselines: dict[str, Path] | None = None, kinds: tuple[str, ...] = GAP_POLICIES,
             parallel: int = 1) -> dict[str, dict[str, float]]:
    """{"split/gap/policy": summary} for FlowDiT open and closed loop, the blind replay and each trained
    baseline (`{kind: checkpoint}`) under each gap; `parallel` lerobot-eval processes at a time."""
    from actionnav.envs.reference_gap import check_gap
    from actionnav.nav_replay.__main__ import save_replay_checkpoint

    replay = out / "replay_expert"
    if not (replay / "config.json").exists():
        save_replay_checkpoint(replay, "expert")
    runs: dict[str, EvalRun] = {}
    for split in splits:
        for gap in map(check_gap, gaps):
            env = {} if gap == "none" else {"reference_gap": gap}
            for kind in kinds:
                if kind == "replay":
                    run = EvalRun(f"gap_{split}_{gap}_replay", replay, split=split,
                                  env_args={**env, "expose_expert_action": True})
                else:  # with no gap this is the modes table's run, reused
                    name = f"flowdit_{split}_{kind}" if gap == "none" else f"gap_{split}_{gap}_{kind}"
                    run = EvalRun(name, policy, split=split, policy_args={"closed_loop": kind == "closed"}, env_args=env)
                runs[f"{split}/{gap}/{kind}"] = run
            for kind, ckpt in (baselines or {}).items():  # with no gap on val: the baselines table's run
                name = f"baseline_{kind}" if gap == "none" and split == "val" else f"gap_{split}_{gap}_{kind}"
                runs[f"{split}/{gap}/{kind}"] = EvalRun(name, ckpt, split=split, env_args={**env, **baseline_env(ckpt)})
    if parallel <= 1:
        return {key: ev(run) for key, run in runs.items()}
    # an episode steps mostly on one thread: several processes with a share of the cores each finish sooner
    with thread_limit(cores_each(parallel)), ThreadPoolExecutor(parallel) as pool:
        return dict(zip(runs, pool.map(ev, runs.values()), strict=True))


def mechanism_rows(policy: Path, ev, gaps: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """{"gap/mechanism": summary}: closed loop on val with one mechanism switched off at a time."""
    from actionnav.envs.reference_gap import check_gap

    rows: dict[str, dict[str, float]] = {}
    for gap in map(check_gap, gaps):
        env = {} if gap == "none" else {"reference_gap": gap}
        for name, (slug, switches) in MECHANISMS.items():
            run = f"mechanism_{gap}_{slug}"
            if not switches:  # the modes or gap table's closed-loop run
                run = "flowdit_val_closed" if gap == "none" else f"gap_val_{gap}_closed"
            rows[f"{gap}/{name}"] = ev(EvalRun(run, policy, policy_args={"closed_loop": True, **switches}, env_args=env))
    return rows


def format_gap_table(rows: dict[str, dict[str, float]]) -> list[str]:
    """SR (%) per split and policy (rows) under each gap (columns)."""
    keys = [k.split("/") for k in rows]
    gaps = list(dict.fromkeys(g for _, g, _ in keys))
    label = {"open": "FlowDiT open loop", "closed": "FlowDiT closed loop", "replay": "blind replay (nav_replay expert)",
             "diffusion": "LeRobot diffusion", "multi_task_dit": "LeRobot multi_task_dit"}
    lines = ["| split | policy | " + " | ".join(gaps) + " |", "|---|---|" + "---:|" * len(gaps)]
    for split, kind in dict.fromkeys((s, k) for s, _, k in keys):
        cells = " | ".join(f"{rows[f'{split}/{g}/{kind}']['SR']:.1f}" for g in gaps)
        lines.append(f"| {split} | {label.get(kind, kind)} | {cells} |")
    return lines


def format_report(results: dict[str, dict[str, dict[str, float]]], meta: dict[str, Any]) -> str:
    head = "| SR (%) | ATE (m) | DA (%) | episodes |"
    lines = [f"# FlowDiT results: {meta['policy']}", "",
             f"References: {meta['references']}. Tasks per category: {meta['tasks_per_category']}. "
             "Metrics: SR success rate, ATE RMSE of time-matched positions against the expert path, "
             "DA share of steps moving within 30 deg of the expert's direction (docs/simulation.md).", ""]
    tables = {
        "modes": ("Open vs closed loop (G1)", "| split | mode "),
        "ablation": (f"Modality ablation (G1 val, {meta['mode']} loop, one checkpoint, parts zeroed)",
                     "| variant | components "),
        "baselines": ("Baselines (G1 val, same data, steps and batch size)", "| policy "),
        "embodiments": (f"Per embodiment (val, {meta['mode']} loop, one checkpoint, no retraining)", "| embodiment "),
    }
    if "mechanisms" in results:
        gaps = list(dict.fromkeys(k.split("/")[0] for k in results["mechanisms"]))
        lines += ["## Closed-loop mechanisms: SR (%) with one switched off (G1 val, one checkpoint)", "",
                  "| variant | " + " | ".join(f"gap {g}" for g in gaps) + " |", "|---|" + "---:|" * len(gaps)]
        for name in MECHANISMS:
            lines.append(f"| {name} | " + " | ".join(f"{results['mechanisms'][f'{g}/{name}']['SR']:.1f}" for g in gaps) + " |")
        lines.append("")
    if "gaps" in results:
        lines += ["## Reference gaps: SR (%) with the reference unlike the world (G1)", "",
                  *format_gap_table(results["gaps"]), ""]
    for key, (title, first) in tables.items():
        if key not in results:
            continue
        lines += [f"## {title}", "", first + head, "|" + "---|" * (first.count("|") + 4)]
        for name, result in results[key].items():
            if key == "ablation":
                lines.append(_row(name, result, ABLATION[name][0]))
            elif key == "modes":
                split, mode = name.split("/")
                lines.append(_row(split, result, mode))
            else:
                lines.append(_row(name, result))
        lines.append("")
    stops = sum(int(r.get("nonfinite_stops", 0)) for table in results.values() for r in table.values())
    lines += [f"Non-finite policy commands, stopped instead of executed: {stops} control step(s) in all runs above.", ""]
    return "\n".join(lines)


def plot_report(results: dict[str, dict[str, dict[str, float]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in TABLES if k in results]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.6), squeeze=False)
    for ax, key in zip(axes[0], keys, strict=True):
        names = list(results[key])
        x = range(len(names))
        ax.bar([i - 0.2 for i in x], [results[key][n]["SR"] for n in names], width=0.4, label="SR %")
        ax.bar([i + 0.2 for i in x], [results[key][n]["DA"] for n in names], width=0.4, label="DA %")
        ax.set_xticks(list(x), names, rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, 100)
        ax.set_title(key)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_report(policy: Path, out: Path, tasks_per_category: int = 4, reference_dataset: str | None = None,
               baselines: tuple[str, ...] = ("diffusion", "multi_task_dit"), embodiments: tuple[str, ...] = ("g1", "drone", "wheeled"),
               mode: str = "open", device: str = "cpu", tables: tuple[str, ...] = DEFAULT_TABLES,
               gaps: tuple[str, ...] = ("none", "appearance", "speed", "offset", "camera", "all"),
               gap_splits: tuple[str, ...] = ("val",), mechanism_gaps: tuple[str, ...] = ("none", "all"),
               gap_modes: tuple[str, ...] = GAP_POLICIES, parallel: int = 1) -> dict[str, Any]:
    policy, out = Path(policy).resolve(), Path(out).resolve()
    if not (policy / "config.json").exists():
        raise FileNotFoundError(f"{policy} is not a saved policy (no config.json); pass the pretrained_model folder.")
    if mode not in ("open", "closed"):
        raise ValueError(f"mode={mode!r}: use 'open' or 'closed'.")
    if set(gap_modes) - set(GAP_POLICIES):
        raise ValueError(f"gap modes {sorted(set(gap_modes) - set(GAP_POLICIES))}: choose from {GAP_POLICIES}")
    unknown = set(tables) - set(TABLES)
    if unknown:
        raise ValueError(f"unknown tables {sorted(unknown)}: choose from {TABLES}")
    out.mkdir(parents=True, exist_ok=True)
    ev = lambda run: evaluate(run, out, tasks_per_category, reference_dataset, device)  # noqa: E731
    results: dict[str, dict[str, dict[str, float]]] = {}
    needs_modes = bool({"modes", "ablation", "baselines", "embodiments"} & set(tables))
    if needs_modes:
        results["modes"] = {}
        for split in ("val", "test"):
            for loop in ("open", "closed"):
                results["modes"][f"{split}/{loop}"] = ev(
                    EvalRun(f"flowdit_{split}_{loop}", policy, split=split, policy_args={"closed_loop": loop == "closed"}))
    closed = mode == "closed"
    if "ablation" in tables:
        results["ablation"] = {}
        for name, (_, switches) in ABLATION.items():
            slug = name.lower().replace(" ", "_").replace("-", "_")
            results["ablation"][name] = (
                results["modes"][f"val/{mode}"] if not switches
                else ev(EvalRun(f"ablation_{slug}_{mode}", policy, policy_args={"closed_loop": closed, **switches})))
    trained = {kind: train_baseline(kind, policy, out, device) for kind in baselines} \
        if {"baselines", "gaps"} & set(tables) else {}
    if "gaps" in tables:
        results["gaps"] = gap_rows(policy, out, ev, gaps, gap_splits, trained, gap_modes, parallel)
    if "mechanisms" in tables:
        results["mechanisms"] = mechanism_rows(policy, ev, mechanism_gaps)
    if baselines and "baselines" in tables:
        results["baselines"] = {f"flowdit ({mode} loop)": results["modes"][f"val/{mode}"]}
        for kind, ckpt in trained.items():
            results["baselines"][kind] = ev(EvalRun(f"baseline_{kind}", ckpt, env_args=baseline_env(ckpt)))
    if embodiments and "embodiments" in tables:
        results["embodiments"] = {
            emb: results["modes"][f"val/{mode}"] if emb == "g1"
            else ev(EvalRun(f"embodiment_{emb}_{mode}", policy, embodiment=emb, policy_args={"closed_loop": closed}))
            for emb in embodiments
        }
    meta = {"policy": str(policy), "tasks_per_category": tasks_per_category, "mode": mode,
            "references": f"Stage I goal videos ({reference_dataset}) on G1 val, expert rehearsals elsewhere"
            if reference_dataset else "the expert's rendered rehearsal of each task"}
    (out / "report.json").write_text(json.dumps({"meta": meta, "results": results}, indent=2))
    (out / "report.md").write_text(format_report(results, meta))
    plot_report(results, out / "report.png")
    return {"meta": meta, "results": results}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="action-agent report", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", required=True, type=Path, help="a FlowDiT pretrained_model folder from lerobot-train")
    ap.add_argument("--out", default="outputs/report", type=Path)
    ap.add_argument("--tasks-per-category", type=int, default=4)
    ap.add_argument("--reference-dataset", default=None,
                    help="Stage I goal-video dataset for the G1 val tasks (default: the expert's rehearsal)")
    ap.add_argument("--baselines", default="diffusion,multi_task_dit", help="comma list; '' to skip")
    ap.add_argument("--embodiments", default="g1,drone,wheeled", help="comma list; '' to skip")
    ap.add_argument("--mode", default="open", choices=["open", "closed"],
                    help="execution mode of the ablation, baseline comparison and per-embodiment rows")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--tables", default=",".join(DEFAULT_TABLES), help=f"comma list of {TABLES}")
    ap.add_argument("--gaps", default="none,appearance,speed,offset,camera,all", help="reference gaps of the gap table")
    ap.add_argument("--gap-splits", default="val", help="comma list of splits for the gap table")
    ap.add_argument("--gap-modes", default=",".join(GAP_POLICIES), help="rows of the gap table: open,closed,replay")
    ap.add_argument("--mechanism-gaps", default="none,all", help="reference gaps of the mechanisms table")
    ap.add_argument("--parallel-evals", type=int, default=1, help="lerobot-eval processes at a time (gap table)")
    a = ap.parse_args(argv)
    split = lambda s: tuple(x for x in s.split(",") if x)  # noqa: E731
    run_report(a.policy, a.out, a.tasks_per_category, a.reference_dataset, split(a.baselines), split(a.embodiments),
               a.mode, a.device, split(a.tables), split(a.gaps), split(a.gap_splits), split(a.mechanism_gaps),
               split(a.gap_modes), a.parallel_evals)
    print((a.out / "report.md").read_text())
    print(f"plot: {a.out / 'report.png'}")
    return 0
