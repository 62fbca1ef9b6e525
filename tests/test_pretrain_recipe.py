"""The paper's recipe through LeRobot's entry points: pretrain on a RECON-layout corpus, fine-tune on G1."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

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
