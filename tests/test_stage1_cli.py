"""CLI end to end, offline: imagine on a photo and on a sim task, a sharded suite with resume, the goal
dataset and its side-car, merging shards with LeRobot's aggregation, and the experiment report."""

from __future__ import annotations

import importlib.util
import json
import os

import cv2
import numpy as np
import pytest

from stage1_agent.cli import main
from stage1_agent.config import Stage1Config
from stage1_agent.synthetic import render_room
from tests.helpers import write_bad_inputs

HAS_SIM = importlib.util.find_spec("actionnav.envs.rehearsal") is not None


@pytest.fixture(scope="module")
def photo_tasks(tmp_path_factory):
    root = tmp_path_factory.mktemp("photos")
    rows = [("straight", "Walk forward three meters and stop", "g1"), ("left", "Stay in place and turn left 90 degrees", "g1"),
            ("right", "Turn right and walk to the door", "wheeled"), ("climb", "Fly forward and turn left", "drone")]
    with open(root / "tasks.jsonl", "w") as fh:
        for i, (tid, instr, emb) in enumerate(rows):
            cv2.imwrite(str(root / f"{tid}.png"), render_room(i, (96, 96))[..., ::-1])
            fh.write(json.dumps({"task_id": tid, "instruction": instr, "embodiment": emb, "image": f"{tid}.png"}) + "\n")
    return root


def test_imagine_on_a_photo_writes_video_and_report(tmp_path, photo_tasks):
    out = tmp_path / "one"
    rc = main(["imagine", "--instruction", "Walk forward and turn left at the end", "--image", str(photo_tasks / "straight.png"),
               "--embodiment", "g1", "--out", str(out), "--generator", "egomotion"])
    folder = out / "tasks" / "straight"
    report = json.loads((folder / "report.json").read_text())
    # no landmark named: the judge checks the walk and the left turn, and accepts the first clip
    assert rc == 0 and report["passed"] and report["stopped"] == ""
    assert (folder / "video.mp4").stat().st_size > 1000 and (out / "stage1.log").exists()
    it = report["history"][0]
    assert {"prompt", "generator", "scores", "critique", "bottleneck", "seconds"} <= set(it)
    assert report["iterations"] == len(report["history"]) == 1 and it["generator"] == "egomotion"



def test_round_two_inputs_get_one_line_and_exit_2_and_write_nothing(tmp_path, photo_tasks, capsys):
    photo = photo_tasks / "straight.png"
    f = write_bad_inputs(tmp_path, photo)
    img = ["--instruction", "walk forward", "--embodiment", "g1", "--image", str(photo)]
    cases = [
        (["--tau", "-5"], "tau"), (["--tau", "nan"], "tau"), (["--tau", "200"], "in [0, 100]"),
        (["--k-max", "0"], "k_max"), (["--k-max", "-1"], "at least 1"), (["--generator", ","], "no generator named"),
        *[(["--memory", str(f[n])], m) for n, m in [
            ("empty.json", "is empty"), ("truncated.json", "not valid JSON"), ("object.json", "not a memory file"),
            ("list.json", "not a memory file"), ("newer.json", "newer than this code"), ("nan.json", "sum_log is nan"),
            ("more.json", "passes (4) is more than")]],
        *[(["--config", str(f[n])], m) for n, m in [
            ("unknown.yaml", "unknown Stage I config keys: ['taus']"), ("toplist.yaml", "mapping of keys"),
            ("tau.yaml", "tau (the pass threshold")]],
    ]
    runs = [(["imagine", *img, *extra], message) for extra, message in cases]
    runs += [
        (["imagine", "--task", "g1_val_straight_line_000", "--image", str(photo), "--instruction", "go"], "drop --image"),
        (["imagine", *img[:4], "--image", str(f["truncated.jpg"])], "truncated or damaged"),
        (["imagine", *img[:4], "--image", str(f["tiny.png"])], "1x1 pixels"),
        (["suite", "--tasks", str(f["emb.jsonl"])], "unknown embodiment 'tank'"),
        (["suite", "--tasks", str(f["noimage.jsonl"])], "give an 'image'"),
        (["suite", "--tasks", str(f["twice.jsonl"])], "task ids occur more than once: ['a']"),
        (["suite", "--sim-suite", "g1", "--split", "val", "--shard", "3/2"], "need 0 <= I < N"),
    ]
    for k, (argv, message) in enumerate(runs):
        out = tmp_path / f"out{k}"
        with pytest.raises(SystemExit) as err:
            main([*argv, "--out", str(out)])
        stderr = capsys.readouterr().err
        assert err.value.code == 2 and message in stderr and "Traceback" not in stderr, (argv, stderr)
        assert len(stderr.strip().splitlines()) <= 2, stderr  # usage line + one error line
        assert not list(out.rglob("*.json")), argv  # no report, and no failure learnt into a memory file


def test_a_generator_pool_given_as_one_string_is_one_generator(tmp_path):
    (tmp_path / "c.yaml").write_text("generators: egomotion\n")
    assert Stage1Config.load(tmp_path / "c.yaml").generators == ["egomotion"]
    assert Stage1Config(generators=" sim, egomotion ").generators == ["sim", "egomotion"]
    assert Stage1Config(tau=100, k_max=1).loop_config().tau == 100.0


@pytest.mark.parametrize("text", ["", "   ", "\t\n"])
def test_a_blank_instruction_is_refused_before_imagining(tmp_path, photo_tasks, text, capsys):
    with pytest.raises(SystemExit) as err:
        main(["imagine", "--instruction", text, "--image", str(photo_tasks / "straight.png"), "--embodiment", "g1",
              "--out", str(tmp_path / "blank")])
    assert err.value.code == 2 and "empty or only whitespace" in capsys.readouterr().err
    assert not (tmp_path / "blank").exists()


def test_bad_inputs_get_one_line_and_exit_2(tmp_path, photo_tasks, capsys):
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "not_an_image.png").write_text("plain text")
    (tmp_path / "tasks.jsonl").write_text('{"instruction": "walk"\n')
    (tmp_path / "blank.jsonl").write_text('{"instruction": "  ", "image": "x.png"}\n')
    photo = str(photo_tasks / "straight.png")
    photo_args = ["--instruction", "walk forward", "--embodiment", "g1"]
    cases = [
        (["imagine", *photo_args, "--image", str(tmp_path / "missing.png"), "--out", str(tmp_path / "o")], "no such file"),
        (["imagine", *photo_args, "--image", str(tmp_path / "not_an_image.png"), "--out", str(tmp_path / "o")],
         "not an image"),
        (["imagine", *photo_args, "--image", photo, "--out", str(tmp_path / "a_file")], "is a file"),
        (["imagine", *photo_args, "--image", photo, "--out", str(tmp_path / "a_file" / "sub")], "is a file"),
        (["imagine", "--task", "g1_val_nothing_999", "--out", str(tmp_path / "o")], "no sim task"),
        (["imagine", *photo_args, "--image", photo, "--vlm", "gpt", "--out", str(tmp_path / "o")], "unknown vlm 'gpt'"),
        (["suite", "--tasks", str(tmp_path / "nowhere.jsonl"), "--out", str(tmp_path / "o")], "no such file"),
        (["suite", "--tasks", str(tmp_path / "tasks.jsonl"), "--out", str(tmp_path / "o")], "does not parse"),
        (["suite", "--tasks", str(tmp_path / "blank.jsonl"), "--out", str(tmp_path / "o")], "non-empty 'instruction'"),
        (["experiment", "--sim-suite", "g1", "--variants", "0", "--out", str(tmp_path / "o")], "at least 1"),
        (["experiment", "--sim-suite", "g1", "--variants", "4", "--variant-start", "-3", "--out", str(tmp_path / "o")],
         "0 or more"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as err:
            main(argv)
        stderr = capsys.readouterr().err
        assert err.value.code == 2 and message in stderr and "Traceback" not in stderr, (argv, stderr)
        assert len(stderr.strip().splitlines()) <= 2  # usage line + one error line


def test_suite_shards_resume_dataset_and_merge(tmp_path, photo_tasks):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from actionnav import schema

    outs = []
    for i in range(2):
        out = tmp_path / f"shard{i}"
        assert main(["suite", "--tasks", str(photo_tasks / "tasks.jsonl"), "--out", str(out), "--shard", f"{i}/2", "--quiet",
                     "--generator", "egomotion"]) == 0
        outs.append(out)
    reports = sorted(p.parent.name for o in outs for p in o.glob("tasks/*/report.json"))
    assert reports == ["climb", "left", "right", "straight"]
    # Resume: a finished task is not redone (its report is untouched).
    mtime = (outs[0] / "tasks" / "straight" / "report.json").stat().st_mtime_ns
    main(["suite", "--tasks", str(photo_tasks / "tasks.jsonl"), "--out", str(outs[0]), "--shard", "0/2", "--quiet", "--generator", "egomotion"])
    assert (outs[0] / "tasks" / "straight" / "report.json").stat().st_mtime_ns == mtime
    side = json.loads((outs[0] / "dataset" / schema.SIDECAR_FILE).read_text())
    assert [e["task_id"] for e in side["episodes"]] == ["straight", "right"]
    merged = tmp_path / "merged"
    assert main(["merge", str(outs[0]), str(outs[1]), "--out", str(merged)]) == 0
    ds = LeRobotDataset("local/stage1_goal_videos", root=merged)
    assert ds.num_episodes == 4 and ds.fps == schema.FPS
    item = ds[0]
    assert tuple(item[schema.REFERENCE_IMAGE].shape) == (3, schema.IMAGE_SIZE, schema.IMAGE_SIZE)
    assert item[schema.ACTION].shape[-1] == 3 and item[schema.TASK]
    side = json.loads((merged / schema.SIDECAR_FILE).read_text())
    assert [e["episode_index"] for e in side["episodes"]] == [0, 1, 2, 3]
    assert {e["task_id"] for e in side["episodes"]} == {"straight", "left", "right", "climb"}
    assert all({"embodiment", "passed", "scores"} <= set(e) for e in side["episodes"])


def test_shards_sharing_one_folder_leave_one_whole_dataset_and_a_crashed_build_loses_nothing(tmp_path, photo_tasks, monkeypatch):
    from actionnav import schema
    from stage1_agent import dataset

    out = tmp_path / "suite"
    for i in range(2):  # both shards write into the same folder
        assert main(["suite", "--tasks", str(photo_tasks / "tasks.jsonl"), "--out", str(out), "--shard", f"{i}/2", "--quiet",
                     "--generator", "egomotion"]) == 0
    side = json.loads((out / "dataset" / schema.SIDECAR_FILE).read_text())
    assert [e["task_id"] for e in side["episodes"]] == ["straight", "left", "right", "climb"]  # suite order, all of them

    def crash(reports, root, repo_id, include_failed):
        (root / "meta").mkdir(parents=True)  # a build cut short after it began writing
        raise OSError("disk full")

    monkeypatch.setattr(dataset, "_build", crash)
    with pytest.raises(OSError, match="disk full"):
        main(["suite", "--tasks", str(photo_tasks / "tasks.jsonl"), "--out", str(out), "--quiet", "--generator", "egomotion"])
    assert json.loads((out / "dataset" / schema.SIDECAR_FILE).read_text()) == side  # the last dataset is untouched
    monkeypatch.undo()
    assert main(["suite", "--tasks", str(photo_tasks / "tasks.jsonl"), "--out", str(out), "--quiet", "--generator", "egomotion"]) == 0
    assert not (out / "dataset.partial").exists() and json.loads((out / "dataset" / schema.SIDECAR_FILE).read_text()) == side


@pytest.mark.slow
def test_experiment_writes_table_and_plot(tmp_path, photo_tasks):
    out = tmp_path / "exp"
    tasks = str(photo_tasks / "tasks.jsonl")
    assert main(["experiment", "--tasks", tasks, "--warmup-tasks", tasks, "--out", str(out), "--quiet", "--generator", "egomotion"]) == 0
    md = (out / "results.md").read_text()
    assert "single-shot" in md and "agentic + memory" in md and "| Pass (judge) |" in md
    assert "agentic + memory, cold start" in md and "learned on 4 warm-up tasks" in md
    assert (out / "results.png").exists()
    res = json.loads((out / "results.json").read_text())
    assert len(res["curves"]["agentic"]) == 5 and res["memory_warmup_tasks"] == 4
    assert len(list((out / "agentic_memory" / "warmup" / "tasks").glob("*/report.json"))) == 4


@pytest.mark.skipif(not HAS_SIM, reason="actionnav.envs.rehearsal not available")
def test_imagine_on_a_sim_task_with_ground_truth(tmp_path):
    os.environ.setdefault("MUJOCO_GL", "egl")
    from actionnav.envs.tasks import make_task_suite

    task = make_task_suite("g1", "train")[0]
    out = tmp_path / "sim"
    main(["imagine", "--task", task.task_id, "--out", str(out), "--generator", "sim"])
    report = json.loads(next(out.glob("tasks/*/report.json")).read_text())
    assert report["generator"] == "sim" and {"collided", "reached_goal", "success"} <= set(report["facts"])
    assert (out / "tasks" / task.task_id / "commands.npy").exists()
    cmds = np.load(out / "tasks" / task.task_id / "commands.npy")
    assert cmds.shape[1] == 3 and np.abs(cmds).max() <= 1.0


@pytest.mark.skipif(not HAS_SIM, reason="actionnav.envs.rehearsal not available")
def test_sim_refinements_change_the_rehearsal():
    os.environ.setdefault("MUJOCO_GL", "egl")
    from stage1_agent.generators.sim import OracleMapRehearsalGenerator
    from stage1_agent.records import MotionPlan, Prompt
    from stage1_agent.tasks import sim_suite

    task = next(t for t in sim_suite("g1") if "obstacle" in t.category)
    gen = OracleMapRehearsalGenerator()  # the clearance asked for is kept from what the planner knows: here, all of it
    ahead = MotionPlan(goal_forward_m=4.0, goal_left_m=0.0)
    a = gen.generate(task, Prompt("", motion=ahead), seed=0)
    b = gen.generate(task, Prompt("", motion=ahead.with_(clearance_m=0.6, speed_scale=0.6)), seed=0)
    assert len(b.frames) > len(a.frames)  # slower
    assert b.info["min_clearance"] >= a.info["min_clearance"] - 1e-6


def test_a_memory_file_that_cannot_be_written_loses_no_finished_task(tmp_path, photo_tasks, monkeypatch):
    """The task's result is written before the long-term memory is flushed."""
    from stage1_agent.memory import LongTermMemory

    def broken(self):
        raise ValueError(f"long-term memory {self.path} has an unknown format")

    monkeypatch.setattr(LongTermMemory, "flush", broken)
    out = tmp_path / "flush"
    with pytest.raises(ValueError, match="unknown format"):
        main(["imagine", "--instruction", "Walk forward three meters and stop", "--image", str(photo_tasks / "straight.png"),
              "--embodiment", "g1", "--out", str(out), "--generator", "egomotion"])
    report = json.loads((out / "tasks" / "straight" / "report.json").read_text())
    assert report["iterations"] >= 1


def test_a_failing_backend_fails_its_task_only_and_resume_retries_it(tmp_path, photo_tasks, monkeypatch, capsys):
    from stage1_agent.generators.egomotion import EgoMotionGenerator

    real = EgoMotionGenerator.generate

    def flaky(self, task, prompt, *, seed):
        if task.task_id == "left":
            raise RuntimeError("CUDA out of memory (simulated)")
        return real(self, task, prompt, seed=seed)

    monkeypatch.setattr(EgoMotionGenerator, "generate", flaky)
    out = tmp_path / "suite"
    argv = ["suite", "--tasks", str(photo_tasks / "tasks.jsonl"), "--out", str(out), "--generator", "egomotion",
            "--no-dataset", "--quiet", "--k-max", "1"]
    assert main(argv) == 1  # a failed task makes the run say so
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["tasks"] == 4 and summary["backend_failed"] == ["left"]
    error = json.loads((out / "tasks" / "left" / "error.json").read_text())
    assert "CUDA out of memory" in error["stopped"] and not (out / "tasks" / "left" / "report.json").exists()
    assert all((out / "tasks" / t / "report.json").exists() for t in ("straight", "right", "climb"))
    monkeypatch.setattr(EgoMotionGenerator, "generate", real)  # the backend is back
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["skipped_finished"] == 3 and summary["backend_failed"] == []
    assert (out / "tasks" / "left" / "report.json").exists() and not (out / "tasks" / "left" / "error.json").exists()


def test_variants_stand_in_for_the_suite_with_fresh_train_range_tasks():
    from actionnav.envs.tasks import make_task_suite
    from stage1_agent.cli import _suite_tasks, build_parser

    args = build_parser().parse_args(["experiment", "--sim-suite", "g1", "--variants", "5", "--variant-start", "77",
                                      "--out", "x"])
    tasks = _suite_tasks(args)
    assert len(tasks) == 5 and all(t.task_id.startswith("g1_trainv77_") for t in tasks)
    assert len({t.category for t in tasks}) >= 3  # the suite's category mix, interleaved
    suite = {(t.scene_seed, t.start_pose) for t in make_task_suite("g1", "train")}
    assert not {(t.sim_task.scene_seed, t.sim_task.start_pose) for t in tasks} & suite  # none of the suite's tasks
    again = _suite_tasks(args)
    assert [t.sim_task.start_pose for t in again] == [t.sim_task.start_pose for t in tasks]  # the same draw each run


def test_a_task_file_asks_a_sim_task_in_other_words(tmp_path):
    import subprocess
    import sys

    from stage1_agent.tasks import load_task_file

    out = tmp_path / "words.jsonl"
    script = os.path.join(os.path.dirname(__file__), os.pardir, "benchmarks", "stage1_wordings.py")
    proc = subprocess.run([sys.executable, script, "--split", "val", "--seed", "3", "--out", str(out)],
                          capture_output=True, text=True, check=True, cwd=tmp_path)
    assert "50 tasks" in proc.stdout
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    changed = [r for r in rows if r["instruction"] != r["was"]]
    assert len(changed) >= 40  # nearly every suite instruction has a phrase the rules reword
    from stage1_agent.intent import stated_past_m

    past = [r for r in changed if stated_past_m(r["was"]) is not None]  # "stop about 2 m beyond it" reworded ...
    assert past and all(stated_past_m(r["instruction"]) == stated_past_m(r["was"]) for r in past)  # ... keeps its distance
    assert any("metres" in r["instruction"] for r in past)
    first = changed[0]
    (task,) = load_task_file(_one_row(tmp_path, {"sim_task": first["sim_task"], "instruction": first["instruction"]}))
    assert task.instruction == first["instruction"] == task.sim_task.instruction
    assert task.task_id == first["sim_task"] and task.sim_task.goal is not None  # same scene, start and goal
    (plain,) = load_task_file(_one_row(tmp_path, {"sim_task": first["sim_task"]}))
    assert plain.instruction == first["was"] and plain.sim_task.start_pose == task.sim_task.start_pose


def _one_row(tmp_path, row: dict) -> os.PathLike:
    path = tmp_path / f"one_{len(list(tmp_path.iterdir()))}.jsonl"
    path.write_text(json.dumps(row) + "\n")
    return path
