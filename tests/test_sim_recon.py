"""The simulated RECON-layout corpus: files convert_recon reads like the release, made resumably."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from actionnav import schema
from actionnav.datasets import convert_recon
from actionnav.datasets.sim_recon import CORPUS_SEED_BASE, CorpusRun, build_corpus, file_name, simulate_run
from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.tasks import make_task_suite


def test_runs_drive_legs_in_their_own_scenes_within_the_wheeled_limits():
    run = simulate_run(CorpusRun(3, legs=2, image_size=32))
    emb = get_embodiment("wheeled")
    n = len(run["commands"])
    assert run["frames"].shape == (n + 1, 32, 32, 3) and run["poses"].shape == (n + 1, 4)
    assert np.abs(run["commands"][:, 0]).max() <= emb.vx_max + 1e-9 and not run["commands"][:, 1].any()
    assert np.hypot(*(run["poses"][-1, :2] - run["poses"][0, :2])) > 1.0  # it went somewhere
    assert not run["collided"].any()
    suite_seeds = {t.scene_seed for s in ("train", "val", "test") for t in make_task_suite("wheeled", s)}
    assert CORPUS_SEED_BASE + 3 not in suite_seeds and min(suite_seeds) < CORPUS_SEED_BASE


def test_corpus_files_have_the_release_layout_resume_and_convert(tmp_path: Path):
    src = tmp_path / "hdf5"
    summary = build_corpus(src, episodes=2, workers=0, legs=1, image_size=32)
    assert summary["this_run_files"] == 2 and summary["peak_rss_mb"] > 0 and not summary["failed"]
    with h5py.File(src / file_name(0)) as f:
        n = len(f["images/rgb_left"])
        assert {k: f[k].shape for k in ("jackal/position", "jackal/yaw", "commands/linear_velocity",
                                           "commands/angular_velocity", "collision/any")} == {
            "jackal/position": (n, 3), "jackal/yaw": (n,), "commands/linear_velocity": (n,),
            "commands/angular_velocity": (n,), "collision/any": (n,)}
        assert bytes(f["images/rgb_left"][0][:2]) == b"\xff\xd8"  # JPEG
        step = np.hypot(*np.diff(f["jackal/position"][:, :2], axis=0).T)
        assert step.max() < get_embodiment("wheeled").vx_max / 3.0 + 0.05  # samples 1/3 s apart
        assert not any(k in f for k in ("timestamps", "timestamp", "time"))
    stamp = (src / file_name(0)).stat().st_mtime_ns
    (src / ".sim_recon_000001.hdf5.partial").write_bytes(b"killed")
    again = build_corpus(src, episodes=3, workers=0, legs=1, image_size=32)
    assert again["this_run_files"] == 1 and again["files"] == 3 and (src / file_name(0)).stat().st_mtime_ns == stamp
    assert not list(src.glob(".*.partial"))
    out = tmp_path / "lerobot"
    assert convert_recon.main(["--src", str(src), "--out", str(out), "--vx-max", "0.8", "--omega-max", "1.5"]) == 0
    side = json.loads((out / schema.SIDECAR_FILE).read_text())
    assert len(side["episodes"]) == 3 and {e["source_file"] for e in side["episodes"]} == {file_name(i) for i in range(3)}
    with pytest.raises(ValueError, match="at least one episode"):
        build_corpus(src, episodes=0)
