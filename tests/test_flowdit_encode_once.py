"""One DINOv2 pass per frame: the live frame once per closed-loop step, the reference once per episode, in batches."""

from __future__ import annotations

import math

import pytest
import torch

from actionnav import schema
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from tests.helpers import tiny_config
from tests.test_flowdit_model import _env_batch


def _count_vision_calls(policy: FlowDiTPolicy, monkeypatch) -> list[int]:
    """Frames per forward of the policy's frozen vision encoder, appended as they happen."""
    vision = policy.model.encoders.vision
    forward = vision.forward
    calls: list[int] = []

    def counted(*args, **kwargs):
        calls.append(int(kwargs["pixel_values"].shape[0]))
        return forward(*args, **kwargs)

    monkeypatch.setattr(vision, "forward", counted)
    return calls


@pytest.mark.parametrize("progress_features", ["vision", "thumbnail"])
def test_closed_loop_encodes_the_live_frame_once_per_step(tiny_backbones, monkeypatch, progress_features):
    """The tracker, the registration pair, the heading servo and the condition share one encoding of the frame."""
    torch.manual_seed(0)
    cfg = tiny_config(tiny_backbones, closed_loop=True, live_flow=True, track_progress=True, servo_gain=1.0,
                      progress_features=progress_features, encoder_batch_size=8)
    policy = FlowDiTPolicy(cfg).eval()
    batch = _env_batch(policy, length=20, padded=20)
    calls = _count_vision_calls(policy, monkeypatch)
    policy.reset()
    policy.select_action(batch)
    assert calls == [8, 8, 4, 1]  # the reference once, in batches of encoder_batch_size; then the live frame
    for step in range(4):
        calls.clear()
        policy.select_action({**batch, schema.LIVE_IMAGE: torch.rand(1, 3, 224, 224)})
        assert calls == [1], (step, calls)


def test_closed_loop_without_live_vision_never_encodes_the_live_frame(tiny_backbones, monkeypatch):
    """use_obs_vision=false with the thumbnail tracker (the deploy preset): the live frame reaches the policy
    through the registration pair, the thumbnails and the servo; the commands still follow the live view."""
    torch.manual_seed(0)
    cfg = tiny_config(tiny_backbones, closed_loop=True, live_flow=True, track_progress=True, servo_gain=1.0,
                      progress_features="thumbnail", use_obs_vision=False, encoder_batch_size=8)
    policy = FlowDiTPolicy(cfg).eval()
    with torch.no_grad():  # off the zero init, so that the condition reaches the actions
        for param in policy.parameters():
            param.add_(0.02 * torch.randn_like(param))
    assert not policy.model.live_vision_used
    batch = _env_batch(policy, length=20, padded=20)
    calls = _count_vision_calls(policy, monkeypatch)
    policy.reset()
    noise = torch.randn(1, cfg.horizon, 3)
    first = policy.select_action(batch, noise=noise)
    assert calls == [8, 8, 4]  # the reference only
    calls.clear()
    moved = policy.select_action({**batch, schema.LIVE_IMAGE: torch.rand(1, 3, 224, 224)}, noise=noise)
    assert calls == [] and torch.isfinite(moved).all()
    policy.reset()
    again = policy.select_action(batch, noise=noise)
    assert torch.equal(first, again)
    policy.reset()  # another live view: another condition (the registration pair), so other commands
    other = policy.select_action({**batch, schema.LIVE_IMAGE: torch.rand(1, 3, 224, 224)}, noise=noise)
    assert not torch.allclose(first, other)


def test_open_loop_step_encodes_nothing_after_the_first(tiny_backbones, monkeypatch):
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones)).eval()
    batch = _env_batch(policy, length=12, padded=12)
    calls = _count_vision_calls(policy, monkeypatch)
    policy.reset()
    policy.select_action(batch)
    assert sum(calls) == 12 and len(calls) == math.ceil(12 / policy.config.encoder_batch_size)
    calls.clear()
    for _ in range(3):
        policy.select_action(batch)
    assert calls == []


def test_open_loop_commands_encode_the_reference_once_in_batches(tiny_backbones, monkeypatch):
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, encoder_batch_size=8)).eval()
    batch = _env_batch(policy, length=21, padded=21)
    calls = _count_vision_calls(policy, monkeypatch)
    commands = policy.open_loop_commands(batch)
    assert commands.shape == (1, 21, 3)
    assert calls == [8, 8, 5]  # every frame of the video once, encoder_batch_size at a time


def test_padding_past_the_reference_is_not_encoded(tiny_backbones, monkeypatch):
    """An env pads the reference to its episode cap by repeating the last frame: those frames cost no encoding,
    and every condition is the one of the unpadded reference."""
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, encoder_batch_size=8)).eval()
    padded, exact = _env_batch(policy, length=12, padded=30), _env_batch(policy, length=12, padded=12)
    calls = _count_vision_calls(policy, monkeypatch)
    language = policy.model.encode_language(padded)
    ref = policy.model.encode_reference(padded[schema.REFERENCE_VIDEO], padded[schema.REFERENCE_LENGTH], language)
    assert calls == [8, 4] and ref.vision.shape[1] == 30
    short = policy.model.encode_reference(exact[schema.REFERENCE_VIDEO], exact[schema.REFERENCE_LENGTH], language)
    positions = torch.arange(30)
    got = policy.model.condition_at(ref, positions, None, rows=torch.zeros(30, dtype=torch.long))
    want = policy.model.condition_at(short, positions, None, rows=torch.zeros(30, dtype=torch.long))
    assert torch.allclose(got, want, atol=1e-5)


def test_batched_open_loop_commands_are_the_step_by_step_ones(tiny_backbones):
    """open_loop_commands samples every step of every reference in one batch; each row's commands are those
    select_action executes step by step on that reference alone (deterministic sampler)."""
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, inference_noise_scale=0.0, ema_alpha=0.3)).eval()
    with torch.no_grad():
        for param in policy.parameters():
            param.add_(0.02 * torch.randn_like(param))
    first, second = _env_batch(policy, length=9, padded=9), _env_batch(policy, length=9, padded=9)
    second[schema.REFERENCE_VIDEO] = second[schema.REFERENCE_VIDEO].flip(1)  # another route
    pair = {k: torch.cat([first[k], second[k]]) for k in first}
    batched = policy.open_loop_commands(pair, chunk=4)  # chunks that straddle the two references
    assert batched.shape == (2, 9, 3) and not torch.allclose(batched[0], batched[1])
    for row, single in enumerate((first, second)):
        policy.reset()
        stepped = torch.stack([policy.select_action(single)[0] for _ in range(9)])
        assert torch.allclose(batched[row], stepped, atol=1e-5), row
