"""build_sim: a small dataset round-trips through LeRobotDataset, and a killed build resumes cleanly."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from actionnav import schema
from actionnav.datasets.build_sim import BuildConfig, build, ordered_ahead, parts_dir_for, plans_to_build
from actionnav.datasets.build_sim import main as build_sim_main
from actionnav.datasets.sim_episodes import align_progress

REPO = "local/actionnav_g1_sim"


def _load(root: Path) -> tuple[LeRobotDataset, dict]:
    ds = LeRobotDataset(REPO, root=root, video_backend="pyav")
    return ds, json.loads((root / schema.SIDECAR_FILE).read_text())


def test_round_trip_small_build(tmp_path, capsys):
    out = tmp_path / "ds"
    summary = build(BuildConfig(out=out, episodes=3, part_size=2, workers=0, perturb_fraction=0.5, splits=("train", "val")))
    assert summary["episodes"] == 3 and not parts_dir_for(out).exists()
    ds, side = _load(out)
    assert ds.num_episodes == 3 and ds.fps == schema.FPS and ds.meta.robot_type == "g1"
    assert set(schema.dataset_features()) <= set(ds.features)
    item = ds[0]
    assert item[schema.LIVE_IMAGE].shape == (3, 224, 224) and item[schema.REFERENCE_IMAGE].shape == (3, 224, 224)
    assert item[schema.STATE].shape == (4,) and item[schema.ACTION].shape == (3,)
    assert float(item[schema.ACTION].abs().max()) <= 1.0 and isinstance(item[schema.TASK], str)
    assert side["splits"] == {"train": [0, 1], "val": [2]} and side["complete"]
    eps = side["episodes"]
    assert [e["episode_index"] for e in eps] == [0, 1, 2]
    assert {"embodiment", "scene_seed", "task_id", "category", "perturbed"} <= set(eps[0])
    assert eps[0]["perturbed"] and not eps[2]["perturbed"]
    assert sum(e["length"] for e in eps) == ds.num_frames
    # An unperturbed episode's reference is its own live frame (up to video compression).
    start = ds.meta.episodes[2]["dataset_from_index"]
    f = ds[start + 5]
    assert float((f[schema.LIVE_IMAGE] - f[schema.REFERENCE_IMAGE]).abs().mean()) < 0.02
    assert build(BuildConfig(out=out, episodes=3, part_size=2, workers=0, perturb_fraction=0.5,
                             splits=("train", "val")))["episodes"] == 3
    # the finished dataset is not reused for other settings, and bad counts are refused, in one line, exit 2
    flags = ["--out", str(out), "--episodes", "3", "--part-size", "2", "--workers", "0", "--perturb-fraction", "0.5",
             "--splits", "train,val"]
    info = (out / "meta" / "info.json").read_bytes()
    for change, message in ((["--episodes", "4"], "episodes 3 -> 4"), (["--embodiment", "wheeled"], "embodiment g1 -> wheeled"),
                            (["--episodes", "0"], "--episodes 0: give at least 1"), (["--episodes", "-3"], "--episodes -3"),
                            (["--part-size", "0"], "--part-size 0"), (["--perturb-fraction", "nan"], "in [0, 1]"),
                            (["--splits", "test"], "give one or both of train,val"),
                            (["--splits", "train"], "splits train,val -> train")):
        capsys.readouterr()
        with pytest.raises(SystemExit) as err:
            build_sim_main([*flags, *change])
        stderr = capsys.readouterr().err
        assert err.value.code == 2 and message in stderr, (change, stderr)
    assert (out / "meta" / "info.json").read_bytes() == info  # nothing was rebuilt or touched


def test_align_progress_is_monotone_nearest():
    ref = np.stack([np.linspace(0, 5, 51), np.zeros(51), np.ones(51), np.zeros(51)], axis=1)
    poses = ref[[0, 5, 5, 20, 18, 40]] + np.array([0.0, 0.3, 0.0, 0.0])
    np.testing.assert_array_equal(align_progress(poses, ref), [0, 5, 5, 20, 20, 40])


def test_resume_after_kill(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "actionnav.datasets.build_sim", "--out", str(out), "--episodes", "4",
           "--part-size", "1", "--workers", "0", "--perturb-fraction", "0"]  # its 3 training episodes
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    first_done = parts_dir_for(out) / "part_0000" / "done.json"
    deadline = time.time() + 240
    while not first_done.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert first_done.exists(), "first part never finished"
    os.killpg(proc.pid, signal.SIGKILL)  # no chance to clean up: worst case
    proc.wait()
    assert not (out / schema.SIDECAR_FILE).exists()
    finished = len(list(parts_dir_for(out).glob("part_*/done.json")))
    rerun = subprocess.run(cmd, check=True, capture_output=True, text=True)
    lines = rerun.stdout.splitlines()
    summary = json.loads("\n".join(lines[max(i for i, line in enumerate(lines) if line == "{"):]))
    assert summary["this_run_episodes"] == 3 - finished  # finished parts (part 0 at least) were reused, not rebuilt
    ds, side = _load(out)
    plans = plans_to_build(BuildConfig(out=out, episodes=4, part_size=1, perturb_fraction=0.0))
    assert ds.num_episodes == 3 and [e["task_id"] for e in side["episodes"]] == [p.task.task_id for p in plans]
    assert sorted({int(x) for x in ds.hf_dataset["episode_index"]}) == [0, 1, 2]
    assert len(ds.hf_dataset) == ds.num_frames == sum(e["length"] for e in side["episodes"])


def test_a_part_with_a_short_video_is_encoded_again(tmp_path, monkeypatch):
    import actionnav.datasets.build_sim as build_sim

    real = build_sim._short_videos
    seen = []

    def flaky(root):
        seen.append(real(root))  # the real check on the real part: nothing missing
        return ["episode 0 observation.images.reference"] if len(seen) == 1 else seen[-1]

    monkeypatch.setattr(build_sim, "_short_videos", flaky)
    out = tmp_path / "ds"
    assert build(BuildConfig(out=out, episodes=2, part_size=2, workers=0, perturb_fraction=0.0,
                             splits=("train", "val")))["episodes"] == 2
    assert len(seen) >= 2 and seen[-1] == []  # the first write was rejected, the part written again until whole
    ds, _ = _load(out)
    assert ds.num_frames == sum(e["length"] for e in _load(out)[1]["episodes"])
    monkeypatch.setattr(build_sim, "_short_videos", lambda root: ["episode 1 observation.images.front"])
    with pytest.raises(RuntimeError, match="vcodec"):
        build(BuildConfig(out=tmp_path / "ds2", episodes=1, part_size=1, workers=0, perturb_fraction=0.0))


def test_workers_run_at_most_a_few_episodes_ahead_of_the_encoder():
    from multiprocessing.pool import ThreadPool

    pulled = []

    def source():
        for i in range(20):
            pulled.append(i)
            yield i

    with ThreadPool(2) as pool:
        out = []
        for value in ordered_ahead(pool, lambda x: x * x, source(), ahead=3):
            assert len(pulled) - len(out) <= 4  # the one being handed over + 3 in flight
            out.append(value)
    assert out == [i * i for i in range(20)]

    def boom(x):
        if x == 2:
            raise ValueError("episode 2 failed")
        return x

    with ThreadPool(2) as pool, pytest.raises(ValueError, match="episode 2"):
        list(ordered_ahead(pool, boom, range(5), ahead=2))


def test_the_streaming_encoder_queue_holds_a_whole_episode(tmp_path, monkeypatch):
    # LeRobot's streaming encoder drops frames once its queue is full; a build feeds frames faster than AV1
    # encodes them, so every episode of a part must fit in the queue.
    sizes = []
    create = LeRobotDataset.create

    def spy(*args, **kwargs):
        sizes.append(kwargs.get("encoder_queue_maxsize", 30))
        return create(*args, **kwargs)

    monkeypatch.setattr(LeRobotDataset, "create", spy)
    build(BuildConfig(out=tmp_path / "ds", episodes=2, part_size=2, workers=0, perturb_fraction=0.0))
    longest = max(e["length"] for e in _load(tmp_path / "ds")[1]["episodes"])
    assert sizes and min(sizes) >= longest


def test_by_default_only_training_episodes_are_written_and_val_alone_is_numbered_from_zero():
    both = plans_to_build(BuildConfig(out=None, episodes=10, splits=("train", "val")))
    train = plans_to_build(BuildConfig(out=None, episodes=10))
    val = plans_to_build(BuildConfig(out=None, episodes=10, splits=("val",)))
    assert {p.split for p in train} == {"train"} and {p.split for p in val} == {"val"}
    assert train == [p for p in both if p.split == "train"]  # same episodes, same numbers, same perturbations
    assert [p.index for p in val] == list(range(len(val))) and [p.task for p in val] == [p.task for p in both if p.split == "val"]
    with pytest.raises(ValueError, match="selects no episode"):
        build(BuildConfig(out=Path("/nonexistent/ds"), episodes=1, splits=("val",)))
