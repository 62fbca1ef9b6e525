"""`action-agent demo`: the pipeline end to end on a CPU, with LeRobot's own entry points.

1. small frozen encoders (random DINOv2/CLIP-text architectures saved locally: no download),
2. a small G1 sim dataset from the expert (`build_sim`),
3. FlowDiT trained briefly with `lerobot-train`,
4. Stage I imagines and validates reference videos for held-out validation tasks (goal-video dataset),
5. `lerobot-eval` on those tasks with the imagined references, open loop and closed loop,
6. one episode executed with `action-agent run` and saved as a rerun recording,
7. a results table (and `results.json`) with what was measured.

Every step is resumable: a finished step is skipped on a rerun with the same --out.
"""

from __future__ import annotations

import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from lerobot_policy_flowdit.subprocs import entry_point as _bin
from lerobot_policy_flowdit.subprocs import run_logged as _run
from lerobot_policy_flowdit.subprocs import say as _say
from lerobot_policy_flowdit.subprocs import cores_each, thread_limit


@dataclass(frozen=True)
class DemoSizes:
    episodes: int = 100  # recipe g1_sim_large's split: 95 training scenes, 5 held out
    perturb_fraction: float = 0.8  # closed loop learns its corrections from the perturbed demonstrations
    train_steps: int = 1600  # with the 100 episodes, about 20 min end to end on 2 cores (README)
    batch_size: int = 8
    model_preset: str = "small"
    flow_image_size: int = 64
    eval_tasks: int = 4  # per task category of the validation split
    gap_fraction: float = 0.0  # training references under another look, start or camera (build_sim --gap-fraction)


QUICK = DemoSizes(episodes=6, train_steps=20, batch_size=4, model_preset="tiny", flow_image_size=32, eval_tasks=1)


def train_losses(log_file: Path) -> list[float]:
    """The training losses lerobot-train logged in `log_file`, in order."""
    return [float(part.split(":")[1]) for line in log_file.read_text().splitlines() if " loss:" in line
            for part in line.split() if part.startswith("loss:")]


def eval_tasks(per_category: int) -> list:
    """The validation tasks lerobot-eval runs with `--env.task_ids=[0..per_category-1]`."""
    from actionnav.envs.tasks import make_task_suite, suite_categories

    return [t for cat in suite_categories("g1") for t in make_task_suite("g1", "val", category=cat)[:per_category]]


def imagine_eval_tasks(out: Path, per_category: int) -> dict:
    """Stage I over the evaluation tasks with the offline backends; writes the goal-video dataset."""
    from stage1_agent.config import Stage1Config
    from stage1_agent.dataset import build_goal_dataset
    from stage1_agent.runner import run_suite, task_dir
    from stage1_agent.tasks import task_from_nav

    tasks = [task_from_nav(t) for t in eval_tasks(per_category)]
    outcome = run_suite(Stage1Config(), tasks, out)
    build_goal_dataset([(task_dir(out, t), r) for t, r in zip(tasks, outcome.reports, strict=True)], out / "dataset")
    reports = outcome.reports
    # read after the loop has finished, to tell the policy's errors from the references' own
    reached = sum(bool(r.get("facts", {}).get("success")) for r in reports)
    return {"tasks": len(reports), "passed": sum(r["passed"] for r in reports), "reach_goal_in_sim": reached,
            "mean_iterations": sum(r["iterations"] for r in reports) / max(1, len(reports))}


def run_demo(out: str | Path = "outputs/demo", quick: bool = False, gap_fraction: float | None = None) -> int:
    from actionnav import schema
    from actionnav.envs.report import format_table, write_report
    from lerobot_flowdit.hardware import native_bf16
    from lerobot_flowdit.tiny_backbones import save_tiny_backbones

    started = time.perf_counter()
    sizes = QUICK if quick else DemoSizes()
    if gap_fraction is not None:
        sizes = replace(sizes, gap_fraction=gap_fraction)
    out = Path(out).resolve()
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    results: dict = {"sizes": asdict(sizes), "timings_s": {}}

    _say("[1/6] small frozen encoders (random weights, real DINOv2 / CLIP-text architectures)")
    vision, text = save_tiny_backbones(out / "backbones")

    data = out / "g1_sim"
    _say(f"[2/6] expert dataset: {sizes.episodes} G1 episodes -> {data}")
    if not (data / schema.SIDECAR_FILE).exists():
        results["timings_s"]["dataset"] = _run(
            [sys.executable, "-m", "actionnav.datasets.build_sim", "--out", str(data), "--recipe", "g1_sim_large",
             "--episodes", str(sizes.episodes), "--perturb-fraction", str(sizes.perturb_fraction),
             "--gap-fraction", str(sizes.gap_fraction), "--splits", "train,val",  # trains on the train split only
             "--repo-id", "local/demo_g1_sim"], logs / "build_sim.log")
    sidecar = json.loads((data / schema.SIDECAR_FILE).read_text())
    results["dataset"] = {"episodes": sidecar["summary"]["episodes"], "frames": sidecar["summary"]["frames"],
                          "train": len(sidecar["splits"]["train"]), "val": len(sidecar["splits"]["val"])}

    run_dir = out / "train"
    ckpt = run_dir / "checkpoints" / "last" / "pretrained_model"
    _say(f"[3/6] lerobot-train --policy.type=flowdit, {sizes.train_steps} steps, preset {sizes.model_preset!r}")
    if not (ckpt / "model.safetensors").exists():
        results["timings_s"]["train"] = _run(
            [_bin("lerobot-train"), "--policy.type=flowdit", "--dataset.repo_id=local/demo_g1_sim",
             f"--dataset.root={data}", f"--dataset.episodes={json.dumps(sidecar['splits']['train'])}",
             f"--policy.vision_backbone={vision}", f"--policy.text_encoder={text}",
             f"--policy.model_preset={sizes.model_preset}", f"--policy.flow_image_size={sizes.flow_image_size}",
             # both training caches: a step reads no video window; bf16 autocast where the CPU has bf16
             # instructions (elsewhere it is emulated and slower than fp32; docs/flowdit.md)
             "--policy.use_feature_cache=true", "--policy.use_frame_cache=true",
             f"--policy.use_amp={str(native_bf16('cpu')).lower()}",
             "--policy.closed_loop=true", "--policy.device=cpu", "--policy.push_to_hub=false",
             # random small encoders carry little place information: track progress on thumbnails instead
             "--policy.progress_features=thumbnail",
             "--wandb.enable=false", f"--steps={sizes.train_steps}", f"--batch_size={sizes.batch_size}",
             f"--save_freq={sizes.train_steps}", "--log_freq=20", "--num_workers=0", f"--output_dir={run_dir}",
             "--policy.optimizer_lr=3e-4"],
            logs / "train.log")
    losses = train_losses(logs / "train.log") if (logs / "train.log").exists() else []
    results["train"] = {"first_loss": losses[0] if losses else None, "last_loss": losses[-1] if losses else None}

    _say(f"[4/6] Stage I: imagine reference videos for {sizes.eval_tasks} validation task(s) per category")
    goal_videos = out / "stage1" / "dataset"
    if not (goal_videos / schema.SIDECAR_FILE).exists():
        start = time.perf_counter()
        results["stage1"] = imagine_eval_tasks(out / "stage1", sizes.eval_tasks)
        results["timings_s"]["stage1"] = time.perf_counter() - start

    _say("[5/6] lerobot-eval on validation scenes with the imagined references, open and closed loop")
    modes = {"open_loop": False, "closed_loop": True}

    def evaluate(mode: str) -> None:
        eval_dir = out / f"eval_{mode}"
        _run([_bin("lerobot-eval"), f"--policy.path={ckpt}", f"--policy.closed_loop={str(modes[mode]).lower()}",
              "--policy.device=cpu", "--policy.use_amp=false", "--env.type=actionnav", "--env.embodiment=g1",
              "--env.split=val", f"--env.task_ids={json.dumps(list(range(sizes.eval_tasks)))}",
              f"--env.metrics_dir={eval_dir}", f"--env.reference_dataset={goal_videos}",
              "--eval.n_episodes=1", "--eval.batch_size=1", f"--output_dir={eval_dir}"], logs / f"eval_{mode}.log")

    todo = [mode for mode in modes if not (out / f"eval_{mode}" / "actionnav_metrics.json").exists()]
    if todo:  # the modes at once, a share of the cores each: an episode is mostly single-threaded stepping
        start = time.perf_counter()
        with thread_limit(cores_each(len(todo))), ThreadPoolExecutor(len(todo)) as pool:
            list(pool.map(evaluate, todo))
        results["timings_s"]["eval"] = time.perf_counter() - start
    tables = {}
    for mode in modes:
        report = write_report(out / f"eval_{mode}")
        tables[mode] = format_table(report)
        results[mode] = report["per_suite"]

    _say("[6/6] one validation episode, closed loop, recorded for rerun")
    run_dir = out / "run"
    if not (run_dir / "episode.rrd").exists():
        first = eval_tasks(1)[0]
        results["timings_s"]["run"] = _run(
            [_bin("action-agent"), "run", "--task", first.task_id, "--policy", str(ckpt), "--out", str(run_dir),
             "--closed-loop", "--allow-unvalidated"], logs / "run.log")
    results["rerun"] = str(run_dir / "episode.rrd")
    results["rerun_frames"] = str(run_dir / "episode.png")

    (out / "results.json").write_text(json.dumps(results, indent=2))
    print("\n=== Action Agent demo (CPU, small random frozen encoders: the numbers show the pipeline works, "
          "not the paper's accuracy) ===")
    print(f"dataset: {results['dataset']}")
    print(f"training: loss {results['train']['first_loss']} -> {results['train']['last_loss']} "
          f"over {sizes.train_steps} steps")
    for mode, table in tables.items():
        print(f"\n{mode}:\n{table}")
    print(f"\ntimings (s): { {k: round(v, 1) for k, v in results['timings_s'].items()} }; "
          f"this run {(time.perf_counter() - started) / 60:.1f} min")
    if "stage1" in results:
        allsuite = {mode: results[mode].get("g1/all", {}) for mode in modes}
        print(f"END TO END (instruction -> Stage I reference -> FlowDiT velocities, {results['stage1']['tasks']} val "
              f"tasks): closed-loop SR {allsuite['closed_loop'].get('SR', float('nan')):.1f}%, open-loop SR "
              f"{allsuite['open_loop'].get('SR', float('nan')):.1f}%; {results['stage1']['reach_goal_in_sim']} of "
              f"{results['stage1']['tasks']} references reach the goal")
        print(f"Stage I: {results['stage1']['passed']}/{results['stage1']['tasks']} reference videos validated "
              f"(mean iterations {results['stage1']['mean_iterations']:.2f}); "
              f"the simulator, checking them after the loop, finds {results['stage1']['reach_goal_in_sim']} of "
              f"{results['stage1']['tasks']} reaching the true goal (the SR of a policy that follows them exactly)")
    print(f"rerun recording: {results['rerun']}  (open it with: rerun {results['rerun']}; "
          f"what it shows, read back from the file: {results['rerun_frames']})")
    print(f"results: {out / 'results.json'}")
    return 0
