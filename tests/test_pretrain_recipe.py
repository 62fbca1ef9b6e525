"""The paper's recipe through LeRobot's entry points: pretrain on a RECON-layout corpus, fine-tune on G1."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from safetensors.torch import load_file

from actionnav.datasets import convert_recon
from actionnav.datasets.sim_recon import build_corpus

LEROBOT_TRAIN = Path(sys.executable).with_name("lerobot-train")
REPO = Path(__file__).resolve().parents[1]
SMALL = ["--policy.model_preset=tiny", "--policy.flow_image_size=32", "--policy.device=cpu", "--policy.use_amp=false",
         "--policy.use_feature_cache=false", "--steps=2", "--batch_size=2", "--save_freq=2", "--num_workers=0",
         "--log_freq=1"]


def _train(config: str, out: Path, extra: list[str]) -> Path:
    cmd = [str(LEROBOT_TRAIN), f"--config_path={REPO / 'configs' / config}", f"--output_dir={out}", *SMALL, *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=REPO,
                          env={**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert (ckpt / "model.safetensors").exists()
    return ckpt


def _normaliser_stats(ckpt: Path) -> dict:
    (path,) = ckpt.glob("policy_preprocessor_step_*_normalizer_processor.safetensors")
    return load_file(path)


@pytest.mark.slow
def test_pretrain_on_the_corpus_then_fine_tune_on_g1_with_the_shipped_configs(tiny_backbones, toy_dataset, tmp_path):
    vision, text = tiny_backbones
    src, corpus = tmp_path / "hdf5", tmp_path / "recon"
    build_corpus(src, episodes=2, workers=0, legs=1, image_size=64)
    assert convert_recon.main(["--src", str(src), "--out", str(corpus), "--vx-max", "0.8", "--omega-max", "1.5"]) == 0
    encoders = [f"--policy.vision_backbone={vision}", f"--policy.text_encoder={text}"]
    pre = _train("pretrain_recon.json", tmp_path / "pretrain", [*encoders, f"--dataset.root={corpus}"])
    repo_id, g1 = toy_dataset
    fine = _train("finetune_g1.json", tmp_path / "finetune",
                  [*encoders, f"--dataset.root={g1}", f"--dataset.repo_id={repo_id}", f"--policy.pretrained_path={pre}", "--seed=7"])
    # Fine-tuning starts from the corpus weights (two AdamW steps at 1e-4 move a weight by at most ~2e-4) ...
    assert json.loads((fine / "config.json").read_text())["type"] == "flowdit"
    before, after = load_file(pre / "model.safetensors"), load_file(fine / "model.safetensors")
    assert before.keys() == after.keys()
    moved = max(float((before[k] - after[k]).abs().max()) for k in before
                if before[k].is_floating_point() and ".cond_norm." not in k)
    assert 0 < moved < 1e-3  # another training seed: a fresh init would differ everywhere
    # the condition norm's running statistics (buffers) do move: they follow the G1 features
    assert any(float((before[k] - after[k]).abs().max()) > 1e-3 for k in before if ".cond_norm." in k)
    # ... and normalises with the G1 data's own statistics, not the corpus's.
    corpus_stats, g1_stats = _normaliser_stats(pre), _normaliser_stats(fine)
    action_keys = [k for k in g1_stats if k.startswith("action.")]
    assert action_keys and any(not (corpus_stats[k] == g1_stats[k]).all() for k in action_keys)
    g1_meta = json.loads((g1 / "meta" / "stats.json").read_text())["action"]
    for k in action_keys:
        stat = k.split(".", 1)[1]
        if stat in g1_meta:
            assert g1_stats[k].tolist() == pytest.approx(g1_meta[stat], rel=1e-4, abs=1e-6)


@pytest.mark.slow
def test_the_hub_layout_copy_converts_and_trains_like_the_hdf5_files(tiny_backbones, tmp_path):
    from lerobot.datasets import LeRobotDataset

    from actionnav.datasets import recon_hub, sim_recon_hub

    src = tmp_path / "hdf5"
    build_corpus(src, episodes=2, workers=0, legs=1, image_size=64)
    limits = ["--vx-max", "0.8", "--omega-max", "1.5"]
    assert convert_recon.main(["--src", str(src), "--out", str(tmp_path / "files"), *limits]) == 0
    assert sim_recon_hub.write_hub_copy(src, tmp_path / "hub") == 2
    with pytest.raises(FileExistsError, match="remove it or pass another --out"):
        sim_recon_hub.write_hub_copy(src, tmp_path / "hub")
    assert recon_hub.main(["--src", str(tmp_path / "hub"), "--out", str(tmp_path / "from_hub"), *limits]) == 0
    files = LeRobotDataset("local/recon", root=tmp_path / "files", video_backend="pyav")
    hub = LeRobotDataset("local/recon_hub", root=tmp_path / "from_hub", video_backend="pyav")
    shapes = lambda ds: {k: tuple(v["shape"]) for k, v in ds.meta.features.items()}  # noqa: E731
    assert shapes(hub) == shapes(files) and hub.fps == files.fps and hub.num_episodes == files.num_episodes
    # commands (the files) and velocities from the 3 Hz poses (the Hub path) describe the same drive
    mean = lambda ds: np.mean([ds.hf_dataset[i]["action"].numpy() for i in range(ds.num_frames)], axis=0)  # noqa: E731
    assert mean(files)[0] > 0.2  # the runs drive forward
    np.testing.assert_allclose(mean(hub), mean(files), atol=0.06)
    vision, text = tiny_backbones
    _train("pretrain_recon.json", tmp_path / "pretrain",
           [f"--policy.vision_backbone={vision}", f"--policy.text_encoder={text}",
            f"--dataset.root={tmp_path / 'from_hub'}", "--dataset.repo_id=local/recon_hub"])


def _summary(sr: float) -> dict:
    return {"g1/all": {"SR": sr, "DA": 50.0, "ATE_m": 0.5}, "g1/turning": {"SR": sr}}


def test_recipe_tables_put_each_policy_in_its_row_and_mark_what_is_missing():
    from benchmarks.pretrain_recipe import _axis_table, _table

    policies = {"scratch_162": {"label": "scratch", "g1_episodes": 162, "eval": {"val/closed": _summary(40.0)}},
                "finetune_162": {"label": "fine-tuned", "g1_episodes": 162, "eval": {"val/closed": _summary(55.0)}},
                "finetune_81": {"label": "fine-tuned", "g1_episodes": 81, "eval": {"val/closed": _summary(45.0)}},
                "pretrain_only": {"label": "zero-shot", "g1_episodes": 0, "eval": {"val/closed": _summary(5.0)}}}
    rows = _table(policies).splitlines()
    assert len(rows) == 2 + 4 and "| zero-shot | 0 | val | closed | 5.0 |" in rows[-1]
    axis = _axis_table(policies, [162, 81, 41]).splitlines()
    assert axis[0].count("val/closed") == 2
    assert axis[2:] == ["| 162 | 40.0 | 55.0 |", "| 81 | - | 45.0 |", "| 41 | - | - |"]


def test_recipe_report_prints_the_tables_of_a_finished_run(tmp_path, capsys):
    from benchmarks.pretrain_recipe import main

    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--report"])
    assert "has no recipe.json" in capsys.readouterr().err
    corpus = {"runs": 2, "samples": 60, "rate_hz": 3.0, "hdf5_mb": 1.5, "episodes": 2, "frames": 200, "fps": 10,
              "build_s_per_run": 3.1, "convert_s": 12.0, "peak_rss_mb_build_or_convert": 900.0}
    policies = {"scratch_162": {"label": "scratch", "g1_episodes": 162,
                                "eval": {"val/closed": _summary(40.0), "test/closed": _summary(30.0)}},
                "finetune_81": {"label": "fine-tuned", "g1_episodes": 81, "eval": {"val/closed": _summary(45.0)}}}
    e2e = {"stage1": {"val": {"tasks": 50, "passed": 31, "reach_goal_in_sim": 30}},
           "policies": {"scratch_162": {"label": "scratch", "g1_episodes": 162, "eval": {"val/closed": _summary(36.0)},
                                        "by_reference": {"val/closed": {"reaching": [17, 30], "missing": [1, 20]}}}}}
    (tmp_path / "recipe.json").write_text(json.dumps({"corpus": corpus, "policies": policies, "end_to_end": e2e}))
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "train_scratch_162.log").write_text(  # lerobot-train's lines, \r-separated by tqdm
        "\r".join(f"INFO step:{100 * (i + 1)} smpl:{800 * (i + 1)} ep:1 epch:0.1 loss:{1.0 / (i + 1):.3f}" for i in range(4)))
    assert main(["--out", str(tmp_path), "--report"]) == 0
    out = capsys.readouterr().out
    assert "Corpus: 2 runs, 60 samples at 3 Hz" in out and "| scratch | 162 | test | closed | 30.0 |" in out
    assert "| 162 | 40.0 | - | 30.0 | - |" in out and "| 81 | - | 45.0 | - | - |" in out  # val columns first
    assert "| scratch_162 | 1.000 | 0.500 | 0.250 | - | - |" in out and "| finetune_81 |" not in out  # no log: no row
    assert "End to end, on Stage I's references" in out
    assert "| scratch | 162 | val | closed | 31 / 50 | 30 / 50 | 36.0 | 17 / 30 | 1 / 20 |" in out
    # a --scratch-only run has no corpus: its report says so instead of failing
    (tmp_path / "recipe.json").write_text(json.dumps({"policies": policies, "end_to_end": e2e}))
    assert main(["--out", str(tmp_path), "--report"]) == 0
    out = capsys.readouterr().out
    assert "No corpus (`--scratch-only`)." in out and "| scratch | 162 | test | closed | 30.0 |" in out


@pytest.mark.parametrize("flags, message", [(["--g1-episodes", "162,x"], "episode counts such as"),
                                            (["--modes", "sideways"], "choose from"),
                                            (["--axis-splits", "train"], "choose from"),
                                            (["--axis-modes", "open"], "choose from --modes"),
                                            (["--g1-episodes", "0"], "positive episode counts")])
def test_recipe_refuses_bad_flags_before_building_anything(flags, message, tmp_path, capsys):
    from benchmarks.pretrain_recipe import main

    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "recipe"), *flags])
    assert message in capsys.readouterr().err and not (tmp_path / "recipe").exists()
