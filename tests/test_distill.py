"""Few-step sampling: the sampler's config rules and distilling a 10-step teacher into a 1-step student."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from huggingface_hub import ModelCard
from lerobot.configs import PreTrainedConfig
from safetensors.torch import load_file

from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.sampling import sample_scheduler
from tests.helpers import save_tiny_checkpoint, tiny_config, window_batch

ONE_STEP = dict(num_inference_steps=1, prediction_type="sample", timestep_spacing="trailing")


def test_sampler_config_rules(tiny_backbones):
    with pytest.raises(ValueError, match="t=0 of 100.*timestep_spacing=trailing"):
        tiny_config(tiny_backbones, num_inference_steps=1)
    with pytest.raises(ValueError, match="prediction_type=sample --policy.timestep_spacing=trailing"):
        tiny_config(tiny_backbones, distill_teacher="x", num_inference_steps=1, timestep_spacing="trailing")
    with pytest.raises(ValueError, match="'epsilon' .* or 'sample'"):
        tiny_config(tiny_backbones, prediction_type="v_prediction")
    assert sample_scheduler(tiny_config(tiny_backbones)).timesteps.tolist()[:2] == [90, 80]  # the paper's 10 steps
    assert sample_scheduler(tiny_config(tiny_backbones, **ONE_STEP)).timesteps.tolist() == [99]  # pure noise
    assert sample_scheduler(tiny_config(tiny_backbones, **{**ONE_STEP, "num_inference_steps": 2})).timesteps.tolist() == [99, 49]


def _student(teacher_path, **overrides) -> FlowDiTPolicy:
    """The student as `lerobot-train --policy.path=TEACHER --policy.distill_teacher=TEACHER ...` makes it."""
    config = PreTrainedConfig.from_pretrained(str(teacher_path))
    config = dataclasses.replace(config, **{"distill_teacher": str(teacher_path), **ONE_STEP, **overrides})
    return FlowDiTPolicy.from_pretrained(teacher_path, config=config)


def _gap(student: FlowDiTPolicy, teacher: FlowDiTPolicy, batches) -> float:
    """Mean squared distance between the student's and the teacher's action blocks from the same noises."""
    student.eval()
    teacher.eval()
    gaps = []
    for batch in batches:
        cond = teacher.model.condition_from_window(batch)
        noise = torch.randn(cond.shape[0], 8, 3, generator=torch.Generator().manual_seed(7))
        gaps.append((student.model.sample(cond, noise) - teacher.model.sample(cond, noise)).pow(2).mean())
    return float(torch.stack(gaps).mean())


def test_distillation_trains_only_the_dit_towards_the_teacher(tiny_backbones, tmp_path, monkeypatch):
    teacher_path = save_tiny_checkpoint(tiny_backbones, tmp_path / "teacher", num_noise_samples=4)
    teacher = FlowDiTPolicy.from_pretrained(teacher_path)
    student = _student(teacher_path)
    trainable = {n for n, p in student.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith("model.dit.") for n in trainable)
    assert {id(p) for p in student.get_optim_params()} == {id(p) for n, p in student.named_parameters() if n in trainable}

    batches = [window_batch(batch_size=4, seed=s) for s in range(4)]
    before = _gap(student, teacher, batches)
    optim = torch.optim.Adam(student.get_optim_params(), lr=3e-3)
    torch.manual_seed(0)
    student.train()
    for step in range(120):
        loss, _ = student.forward(batches[step % len(batches)])
        optim.zero_grad()
        loss.backward()
        optim.step()
    after = _gap(student, teacher, batches)
    assert after < 0.3 * before, (before, after)  # one step lands near where ten land
    for name, value in teacher.model.state_dict().items():  # the condition is still the teacher's
        if not name.startswith("dit."):
            assert torch.equal(student.model.state_dict()[name], value), name

    student.save_pretrained(tmp_path / "student")  # no teacher inside; reloads as a 1-step sampler
    saved = load_file(tmp_path / "student" / "model.safetensors")
    assert saved.keys() == load_file(teacher_path / "model.safetensors").keys()
    again = FlowDiTPolicy.from_pretrained(tmp_path / "student")
    assert again.model.sample_scheduler.timesteps.tolist() == [99] and again.model.teacher is None
    assert _gap(again, teacher, batches) == pytest.approx(after, rel=1e-5)
    monkeypatch.setattr(ModelCard, "validate", lambda self, *a, **k: None)  # the schema check is online
    card, teacher_card = (str(p.generate_model_card("local/toy", "flowdit", None, None)) for p in (again, teacher))
    assert "sample prediction; DDIM 1 steps (trailing), distilled from" in card
    assert "epsilon prediction; DDIM 10 steps (leading) |" in teacher_card
    params = [line for line in card.splitlines() if line.startswith("| trainable parameters")]
    assert params and params[0] in teacher_card  # the same model, although only its DiT was in the optimiser


def test_a_student_not_started_from_its_teacher_is_refused(tiny_backbones, tmp_path):
    teacher_path = save_tiny_checkpoint(tiny_backbones, tmp_path / "teacher")
    student = _student(teacher_path)
    with torch.no_grad():
        next(student.model.flow.parameters()).add_(0.1)  # as if loaded from another checkpoint
    with pytest.raises(ValueError, match="differ from the teacher.*--policy.path"):
        student.forward(window_batch())
    other = _student(teacher_path, closed_loop=True)
    with pytest.raises(ValueError, match="closed_loop: teacher False, student True"):
        other.forward(window_batch())
    with pytest.raises(FileNotFoundError, match="pretrained_model folder"):
        _student(teacher_path, distill_teacher=str(tmp_path)).forward(window_batch())
