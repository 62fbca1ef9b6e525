"""FlowDiT through LeRobot's own tooling: lerobot-train discovery, checkpoints, processors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.policies.factory import make_pre_post_processors
from safetensors.torch import load_file

from actionnav import schema
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.processor_flowdit import make_flowdit_pre_post_processors
from tests.helpers import tiny_config, toy_frames

LEROBOT_TRAIN = Path(sys.executable).with_name("lerobot-train")


@pytest.fixture(scope="module")
def trained_checkpoint(toy_dataset, tiny_backbones, tmp_path_factory) -> Path:
    repo_id, root = toy_dataset
    vision, text = tiny_backbones
    out = tmp_path_factory.mktemp("train") / "run"
    cmd = [
        str(LEROBOT_TRAIN), "--policy.type=flowdit", f"--dataset.repo_id={repo_id}", f"--dataset.root={root}",
        f"--policy.vision_backbone={vision}", f"--policy.text_encoder={text}", "--policy.model_preset=tiny",
        "--policy.flow_image_size=32", "--policy.device=cpu", "--policy.push_to_hub=false",
        "--wandb.enable=false", "--steps=3", "--batch_size=2", "--save_freq=3", "--num_workers=0",
        f"--output_dir={out}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert (ckpt / "model.safetensors").exists()
    return ckpt


def _observation(length: int = 12) -> dict:
    """An unbatched env-style observation after LeRobot's preprocess_observation."""
    video = torch.from_numpy(toy_frames(length)).float()[None]  # (1, T, H, W, 3), 0..255
    return {
        schema.LIVE_IMAGE: torch.rand(1, 3, 224, 224),
        schema.STATE: torch.zeros(1, 4),
        schema.REFERENCE_VIDEO: video,
        schema.REFERENCE_LENGTH: torch.tensor([[float(length)]]),
        "task": ["walk toward the table"],
    }


def _rollout(policy, pre, post, steps: int = 4, seed: int = 0) -> torch.Tensor:
    policy.eval()
    policy.reset()
    torch.manual_seed(seed)
    return torch.stack([post(policy.select_action(pre(_observation()))) for _ in range(steps)])


def test_lerobot_train_checkpoint_reloads_and_runs(trained_checkpoint):
    policy = FlowDiTPolicy.from_pretrained(trained_checkpoint)
    assert policy.config.model_preset == "tiny"
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(trained_checkpoint))
    actions = _rollout(policy, pre, post)
    assert actions.shape == (4, 1, 3)
    assert torch.isfinite(actions).all() and actions.abs().max() <= 1.0
    # Same checkpoint, same seed -> same actions, after a fresh load.
    again = FlowDiTPolicy.from_pretrained(trained_checkpoint)
    pre2, post2 = make_pre_post_processors(again.config, pretrained_path=str(trained_checkpoint))
    assert torch.equal(actions, _rollout(again, pre2, post2))


def test_save_pretrained_round_trip(tiny_backbones, tmp_path):
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones))
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.01 * torch.randn_like(p))  # move off the zero init so the comparison means something
    policy.save_pretrained(tmp_path)
    loaded = FlowDiTPolicy.from_pretrained(tmp_path)
    pre, post = make_flowdit_pre_post_processors(policy.config)
    a = _rollout(policy, pre, post, seed=5)
    b = _rollout(loaded, pre, post, seed=5)
    assert torch.equal(a, b)
    assert a.abs().sum() > 0


def test_preprocessor_tokenises_resizes_and_normalises(tiny_backbones):
    cfg = tiny_config(tiny_backbones)
    stats = {schema.ACTION: {"min": torch.tensor([-0.5, -0.2, -1.0]), "max": torch.tensor([1.0, 0.2, 1.0])}}
    pre, post = make_flowdit_pre_post_processors(cfg, dataset_stats=stats)
    raw = {
        schema.REFERENCE_IMAGE: torch.rand(1, 5, 3, 96, 128),  # a batched window at another resolution
        schema.ACTION: torch.tensor([[-0.5, 0.2, 0.0]]),
        "task": "walk toward the table",
    }
    out = pre(raw)
    assert out[schema.REFERENCE_IMAGE].shape == (1, 5, 3, 224, 224)
    assert abs(out[schema.REFERENCE_IMAGE].mean().item()) < 2.5  # ImageNet-normalised, not 0..1
    assert out["observation.language.tokens"].shape == (1, 77)
    assert torch.allclose(out[schema.ACTION], torch.tensor([[-1.0, 1.0, 0.0]]))  # min-max to [-1, 1]
    back = post(torch.tensor([[-1.0, 1.0, 0.0]]))
    assert torch.allclose(back, torch.tensor([[-0.5, 0.2, 0.0]]))


def test_postprocessor_never_emits_unsafe_velocities(tiny_backbones):
    cfg = tiny_config(tiny_backbones)
    stats = {schema.ACTION: {"min": torch.tensor([-3.0, -3.0, -3.0]), "max": torch.tensor([3.0, 3.0, 3.0])}}
    _, post = make_flowdit_pre_post_processors(cfg, dataset_stats=stats)
    out = post(torch.tensor([[0.5, 5.0, -0.5], [float("nan"), 0.1, 0.1]]))
    assert torch.equal(out, torch.tensor([[1.0, 1.0, -1.0], [0.0, 0.0, 0.0]]))


def test_a_non_finite_command_stops_the_robot_in_physical_units(tiny_backbones, caplog):
    """With an asymmetric action range 0 normalised is forward motion, so a NaN must become 0 m/s, not 0 normalised."""
    from lerobot_flowdit.postprocess import VelocityPostProcess

    cfg = tiny_config(tiny_backbones)
    stats = {schema.ACTION: {"min": torch.tensor([0.0, -0.2, -1.0]), "max": torch.tensor([0.8, 0.2, 1.0])}}
    _, post = make_flowdit_pre_post_processors(cfg, dataset_stats=stats)
    smooth = VelocityPostProcess(ema_alpha=0.3, yaw_scale=1.0, limit=1.0)
    assert torch.allclose(post(smooth(torch.zeros(1, 3))), torch.tensor([[0.4, 0.0, 0.0]]))  # "0" walks
    with caplog.at_level("WARNING"):
        out = post(smooth(torch.tensor([[0.0, float("nan"), 0.0], [0.0, 0.0, float("inf")]])))
    assert torch.equal(out, torch.zeros(2, 3))
    assert "non-finite" in caplog.text


def test_accelerate_launch_two_cpu_processes(toy_dataset, tiny_backbones, tmp_path):
    """`accelerate launch --num_processes 2` of lerobot-train: two gloo ranks on the CPU."""
    repo_id, root = toy_dataset
    vision, text = tiny_backbones
    out = tmp_path / "ddp"
    cmd = [
        str(LEROBOT_TRAIN.with_name("accelerate")), "launch", "--multi_gpu", "--num_processes", "2",
        "--num_machines", "1", "--mixed_precision", "no", "--dynamo_backend", "no",
        "-m", "lerobot.scripts.lerobot_train", "--policy.type=flowdit", f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}", f"--policy.vision_backbone={vision}", f"--policy.text_encoder={text}",
        "--policy.model_preset=tiny", "--policy.flow_image_size=32", "--policy.device=cpu",
        "--policy.push_to_hub=false", "--wandb.enable=false", "--steps=2", "--batch_size=2", "--save_freq=2",
        "--num_workers=0", f"--output_dir={out}",
    ]
    # One thread per rank: two ranks with several threads each on a small CPU oversubscribe it many times over.
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Effective batch size: 2 x 2 = 4" in proc.stdout + proc.stderr
    last = out / "checkpoints" / "last"
    # Both steps ran, on two ranks of batch 2 (the state a resume would check the world size against).
    state = json.loads((last / "training_state" / "training_step.json").read_text())
    assert state == {"step": 2, "num_processes": 2, "batch_size": 2}
    assert last.resolve().name == "000002"
    optimizer = load_file(last / "training_state" / "optimizer_state.safetensors")
    assert {float(v) for k, v in optimizer.items() if k.endswith("step")} == {2.0}  # two AdamW updates
    trained = FlowDiTPolicy.from_pretrained(last / "pretrained_model")
    assert all(torch.isfinite(p).all() for p in trained.parameters())
    # The DiT's read-out starts at exactly zero (adaLN-Zero; a fresh policy's is) and only an optimiser step on
    # a real gradient moves it (the warm-up's first step has lr 0: this is the second update's doing).
    fresh, weights = FlowDiTPolicy(trained.config).state_dict(), trained.state_dict()
    for name in ("model.dit.final.linear.weight", "model.dit.final.linear.bias"):
        assert not fresh[name].any() and weights[name].any(), name


def test_checkpoint_processors_load_with_only_the_policy_module(trained_checkpoint):
    """Loading a checkpoint's pipelines must not depend on the plugin having been imported first."""
    code = (
        "import sys\n"
        "from lerobot.policies.factory import make_pre_post_processors\n"
        "from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy\n"
        f"p = FlowDiTPolicy.from_pretrained({str(trained_checkpoint)!r})\n"
        f"pre, post = make_pre_post_processors(p.config, pretrained_path={str(trained_checkpoint)!r})\n"
        "print(sorted(type(s).__name__ for s in pre.steps))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "BackboneImageProcessorStep" in proc.stdout


def test_lerobot_train_distils_a_checkpoint_into_a_one_step_sampler(trained_checkpoint, toy_dataset, tmp_path):
    """The distillation stage is a lerobot-train run from the teacher's checkpoint; its result loads the same way."""
    repo_id, root = toy_dataset
    out = tmp_path / "distilled"
    cmd = [
        str(LEROBOT_TRAIN), f"--policy.path={trained_checkpoint}", f"--policy.distill_teacher={trained_checkpoint}",
        "--policy.num_inference_steps=1", "--policy.prediction_type=sample", "--policy.timestep_spacing=trailing",
        f"--dataset.repo_id={repo_id}", f"--dataset.root={root}", "--policy.push_to_hub=false",
        "--wandb.enable=false", "--steps=2", "--batch_size=2", "--save_freq=2", "--num_workers=0",
        f"--output_dir={out}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    student = FlowDiTPolicy.from_pretrained(out / "checkpoints" / "last" / "pretrained_model")
    teacher = FlowDiTPolicy.from_pretrained(trained_checkpoint)
    assert student.config.num_inference_steps == 1 and student.config.distill_teacher == str(trained_checkpoint)
    changed = {name for name, value in teacher.state_dict().items() if not torch.equal(student.state_dict()[name], value)}
    assert changed and all(name.startswith("model.dit.") for name in changed)  # the DiT trained, nothing else
    pre, post = make_pre_post_processors(student.config, pretrained_path=str(trained_checkpoint))
    actions = _rollout(student, pre, post)
    assert torch.isfinite(actions).all() and actions.abs().max() <= 1.0
