"""FlowDiT model behaviour: loss, sampling, determinism, caching, modality switches, frozen encoders."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from actionnav import schema
from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from lerobot_flowdit.params import parameter_table
from tests.helpers import policy_features, tiny_config, toy_frames, window_batch


def test_paper_preset_parameter_budget():
    table = parameter_table(FlowDiTConfig(device="cpu"))
    assert table["condition dim"] == 768 + 256 + 768 + 512
    assert table["total trainable"] == 45_542_723 and table["flow CNN"] == 5_624_640
    for doc in ("README.md", "docs/flowdit.md"):  # the number the docs give is this one
        text = (Path(__file__).resolve().parents[1] / doc).read_text()
        assert f"paper preset: {table['total trainable'] / 1e6:.2f}M" in text, doc


def test_paper_defaults():
    cfg = FlowDiTConfig(device="cpu")
    assert (cfg.horizon, cfg.n_layers, cfg.hidden_dim, cfg.n_heads) == (8, 8, 512, 8)
    assert (cfg.num_train_timesteps, cfg.beta_start, cfg.beta_end, cfg.num_inference_steps) == (100, 1e-4, 2e-2, 10)
    assert cfg.get_optimizer_preset().lr == 1e-4
    assert cfg.vision_backbone == "facebook/dinov2-base"
    assert cfg.image_size == 224


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"n_action_steps": 9}, "n_action_steps"),
        ({"hidden_dim": 100, "n_heads": 8}, "hidden_dim"),
        ({"reference_offsets": (0,)}, "reference_offsets"),
        ({"reference_offsets": (4, 2)}, "reference_offsets"),
        ({"reference_offsets": (2, 4, 6)}, "include 0"),
        ({"model_preset": "huge"}, "model_preset"),
        ({"num_inference_steps": 500}, "num_inference_steps"),
        ({"beta_start": 0.1, "beta_end": 0.01}, "beta_start"),
        ({"prediction_type": "v_prediction"}, "prediction_type"),
        ({"num_noise_samples": 0}, "num_noise_samples"),
        ({"modality_dropout": 1.0}, "modality_dropout"),
        (dict(use_goal_vision=False, use_goal_flow=False, use_obs_vision=False, use_language=False), "switch"),
    ],
)
def test_invalid_config_names_the_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        FlowDiTConfig(device="cpu", **overrides)


def test_closed_loop_needs_live_camera(tiny_backbones):
    cfg = tiny_config(tiny_backbones, closed_loop=True)
    cfg.input_features.pop(schema.LIVE_IMAGE)
    with pytest.raises(ValueError, match="closed_loop"):
        cfg.validate_features()


@pytest.fixture(scope="module")
def policy(tiny_backbones):
    torch.manual_seed(0)
    return FlowDiTPolicy(tiny_config(tiny_backbones))


def test_frozen_encoders_are_not_trainable(policy):
    names = [n for n, _ in policy.named_parameters()]
    assert names and not any("encoders" in n for n in names)
    assert not any(k.startswith("model.encoders") for k in policy.state_dict())
    assert all(not p.requires_grad for p in policy.model.encoders.vision.parameters())
    trainable = {id(p) for p in policy.get_optim_params()}
    assert not trainable & {id(p) for p in policy.model.encoders.text.parameters()}


def test_sample_shape_finite_and_seeded(policy):
    policy.eval()
    batch = window_batch()
    torch.manual_seed(3)
    a = policy.predict_action_chunk(batch)
    torch.manual_seed(3)
    b = policy.predict_action_chunk(batch)
    assert a.shape == (2, 8, 3)
    assert torch.isfinite(a).all() and a.abs().max() <= 1.0
    assert torch.equal(a, b)


def test_overfitting_a_tiny_batch_lowers_the_loss(tiny_backbones):
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones))
    batch = window_batch(batch_size=4)
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=3e-3)

    def eval_loss() -> float:
        torch.manual_seed(123)  # same noise and timesteps for both measurements
        with torch.no_grad():
            return policy.forward(batch)[0].item()

    before = eval_loss()
    for _ in range(150):
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert eval_loss() < 0.6 * before


def test_padded_steps_do_not_count(policy):
    batch = window_batch()
    batch["action_is_pad"][:, 4:] = True
    other = dict(batch, **{schema.ACTION: batch[schema.ACTION].clone()})
    other[schema.ACTION][:, 4:] = 0.9  # changes only padded steps
    torch.manual_seed(0)
    a = policy.forward(batch)[0]
    torch.manual_seed(0)
    b = policy.forward(other)[0]
    assert torch.allclose(a, b)


def test_a_non_finite_loss_stops_training_naming_the_rows(policy):
    """A NaN action must not train (and then be saved as a checkpoint): forward raises, naming the batch's rows."""
    import pytest

    batch = window_batch(batch_size=2)
    batch[schema.ACTION][1, 3, 0] = float("nan")
    batch["episode_index"], batch["frame_index"] = torch.tensor([4, 7]), torch.tensor([12, 30])
    with pytest.raises(FloatingPointError, match=r"episodes \[4, 7\], frames \[12, 30\]"):
        policy.forward(batch)


def test_each_modality_switch_changes_the_condition(tiny_backbones):
    batch = window_batch()
    torch.manual_seed(0)
    full = FlowDiTPolicy(tiny_config(tiny_backbones)).eval()  # switches are an inference-time ablation
    reference = full.model.condition_from_window(batch)
    dims = full.model.encoders.vision_dim, 256, full.model.encoders.vision_dim, full.model.encoders.text_dim
    bounds = torch.tensor((0, *dims)).cumsum(0).tolist()
    for i, switch in enumerate(("use_goal_vision", "use_goal_flow", "use_obs_vision", "use_language")):
        full.model.config = dataclasses.replace(full.config, **{switch: False})
        cond = full.model.condition_from_window(batch)
        lo, hi = bounds[i], bounds[i + 1]
        assert not torch.allclose(cond, reference)
        assert torch.count_nonzero(cond[:, lo:hi]) == 0
        assert torch.allclose(torch.cat([cond[:, :lo], cond[:, hi:]], 1), torch.cat([reference[:, :lo], reference[:, hi:]], 1))
    full.model.config = full.config


def _env_batch(policy, length: int = 20, padded: int = 24) -> dict[str, torch.Tensor]:
    video = torch.from_numpy(toy_frames(length))
    video = torch.cat([video, video[-1:].expand(padded - length, -1, -1, -1)]).float()[None]  # (1, T, H, W, 3)
    return {
        schema.REFERENCE_VIDEO: video,
        schema.REFERENCE_LENGTH: torch.tensor([[float(length)]]),
        schema.LIVE_IMAGE: torch.rand(1, 3, 224, 224),
        "observation.language.tokens": torch.randint(4, 60, (1, 77), generator=torch.Generator().manual_seed(1)),
        "observation.language.attention_mask": torch.ones(1, 77, dtype=torch.long),
    }


@pytest.mark.parametrize("offsets", [(0, 2, 4, 6, 8), (-2, 0, 2, 4, 6, 8), (-3, -1, 0, 3)])
def test_reference_cache_matches_window_path(tiny_backbones, offsets):
    """The per-episode cache gives the condition a dataset window of the same frames gives, past frames
    clamped to the first one as LeRobot pads a window at an episode's start."""
    from lerobot_flowdit.encoders import prepare_frames

    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, reference_offsets=offsets)).eval()
    batch = _env_batch(policy)
    ref = policy.model.encode_reference(batch[schema.REFERENCE_VIDEO], batch[schema.REFERENCE_LENGTH],
                                        policy.model.encode_language(batch))
    for start in (0, 1, 7, 17):
        idx = [min(max(start + o, 0), 19) for o in policy.config.reference_offsets]
        window = prepare_frames(batch[schema.REFERENCE_VIDEO][:, idx], 224)
        win_batch = {**batch, schema.REFERENCE_IMAGE: window}
        expected = policy.model.condition_from_window(win_batch)
        got = policy.model.condition_at(ref, torch.tensor([start]), None)
        assert torch.allclose(got, expected, atol=1e-5)


def test_cached_and_uncached_select_action_agree_and_encode_once(tiny_backbones, monkeypatch):
    torch.manual_seed(0)
    cached = FlowDiTPolicy(tiny_config(tiny_backbones))
    uncached = FlowDiTPolicy(tiny_config(tiny_backbones, cache_reference_features=False))
    uncached.load_state_dict(cached.state_dict())
    batch = _env_batch(cached)
    calls = []
    real = cached.model.encode_reference
    monkeypatch.setattr(cached.model, "encode_reference", lambda *a: calls.append(1) or real(*a))
    for policy in (cached, uncached):
        policy.eval()
        policy.reset()
    for step in range(6):
        noise = torch.randn(1, 8, 3, generator=torch.Generator().manual_seed(step))
        a = cached.select_action(batch, noise=noise.clone())
        b = uncached.select_action(batch, noise=noise.clone())
        assert a.shape == (1, 3) and torch.isfinite(a).all()
        assert torch.allclose(a, b, atol=1e-5)
    assert len(calls) == 1  # features computed once per episode
    cached.reset()
    cached.select_action(batch)
    assert len(calls) == 2  # and again after reset, for the next episode


def test_closed_loop_progress_tracking_moves_forward(tiny_backbones):
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, closed_loop=True))
    policy.eval()
    batch = _env_batch(policy)
    video = batch[schema.REFERENCE_VIDEO]
    positions = []
    for step in (0, 3, 6, 9):
        live = (video[:, step].permute(0, 3, 1, 2) / 255.0)
        from lerobot_flowdit.encoders import prepare_frames

        policy.select_action({**batch, schema.LIVE_IMAGE: prepare_frames(live, 224)})
        positions.append(int(policy._position))
    assert positions == sorted(positions) and positions[-1] > positions[0]


def test_post_processing_bounds_and_smooths(policy):
    from lerobot_flowdit.postprocess import VelocityPostProcess

    post = VelocityPostProcess(ema_alpha=0.5, yaw_scale=2.0, limit=1.0)
    first = post(torch.tensor([[0.2, 0.1, 0.3]]))
    assert torch.allclose(first, torch.tensor([[0.2, 0.1, 0.6]]))
    assert torch.isnan(post(torch.tensor([[0.2, float("nan"), 0.3]]))).all()  # the whole row: stop, later
    second = post(torch.tensor([[1.0, 0.0, 5.0]]))  # smoothed against the last good command
    assert torch.allclose(second, torch.tensor([[0.6, 0.05, 1.0]]))
    post.reset()
    assert torch.allclose(post(torch.tensor([[1.0, 0.0, 0.0]])), torch.tensor([[1.0, 0.0, 0.0]]))


def test_policy_features_roundtrip():
    inputs, outputs = policy_features()
    assert schema.REFERENCE_IMAGE in inputs and schema.ACTION in outputs


@pytest.mark.parametrize("dtype", ["int8", "bfloat16"])
def test_low_precision_sampling_is_close_to_fp32_and_never_saved(tiny_backbones, dtype):
    torch.manual_seed(0)
    fp32 = FlowDiTPolicy(tiny_config(tiny_backbones))
    with torch.no_grad():
        for p in fp32.parameters():
            p.add_(0.02 * torch.randn_like(p))
    low = FlowDiTPolicy(tiny_config(tiny_backbones, inference_dtype=dtype))
    low.load_state_dict(fp32.state_dict())
    batch = window_batch()
    noise = torch.randn(2, 8, 3, generator=torch.Generator().manual_seed(0))
    a = fp32.eval().predict_action_chunk(batch, noise=noise.clone())
    b = low.eval().predict_action_chunk(batch, noise=noise.clone())
    assert b.dtype == torch.float32 and torch.isfinite(b).all() and 0 < (a - b).abs().max() < 0.1
    assert set(low.state_dict()) == set(fp32.state_dict())  # the low-precision copy is not part of the model
    assert all(p.dtype == torch.float32 for p in low.parameters())  # training weights stay fp32
    copy = low.model._fast
    if dtype == "bfloat16":
        assert copy.action_in.weight.dtype == torch.bfloat16  # stored so, not cast per call
    low.train()
    assert low.model._fast is None  # rebuilt after training may have changed the weights
    low.eval().predict_action_chunk(batch, noise=noise.clone())
    assert low.model._fast is not copy
    with torch.no_grad():
        low.model.dit.final.linear.bias.fill_(0.5)  # a trained-looking change, then a reload of the old weights
    stale = low.model._fast
    low.load_state_dict(fp32.state_dict())
    assert low.model._fast is None and stale is not None
    assert torch.allclose(low.eval().predict_action_chunk(batch, noise=noise.clone()), b)


@pytest.mark.parametrize("dtype", ["int8", "bfloat16"])
def test_low_precision_vision_encoder_stays_close_to_fp32(tiny_backbones, dtype):
    fp32 = FlowDiTPolicy(tiny_config(tiny_backbones)).eval()
    low = FlowDiTPolicy(tiny_config(tiny_backbones, encoder_dtype=dtype)).eval()
    low.load_state_dict(fp32.state_dict())
    images = torch.randn(3, 3, 224, 224, generator=torch.Generator().manual_seed(1))
    a, b = fp32.model.encoders.encode_images(images), low.model.encoders.encode_images(images)
    assert b.dtype == torch.float32 and b.shape == a.shape
    rel = ((a - b).norm(dim=-1) / a.norm(dim=-1)).max()
    assert 0 < rel < 0.1
    if dtype == "int8":
        assert low.model.encoders._int8 is not None and fp32.model.encoders._int8 is None
    else:
        assert next(low.model.encoders.vision.parameters()).dtype == torch.bfloat16


def test_a_loaded_policy_switches_precision_for_the_accuracy_benchmark(tiny_backbones):
    from benchmarks.action_accuracy import set_precision

    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones)).eval()
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.02 * torch.randn_like(p))
    batch = window_batch()
    noise = torch.randn(2, 8, 3, generator=torch.Generator().manual_seed(0))
    fp32 = policy.predict_action_chunk(batch, noise=noise.clone())
    set_precision(policy, "dit-int8")
    int8 = policy.predict_action_chunk(batch, noise=noise.clone())
    assert policy.model._fast is not None and 0 < (int8 - fp32).abs().max() < 0.5
    set_precision(policy, "encoder-int8")
    policy.predict_action_chunk(batch, noise=noise.clone())
    assert policy.model._fast is None and policy.model.encoders.vision_dtype == "int8"
    set_precision(policy, "float32")  # back to exactly the float32 actions
    assert torch.equal(policy.predict_action_chunk(batch, noise=noise.clone()), fp32)
    with pytest.raises(SystemExit, match="dit-int8"):
        set_precision(policy, "int4")


def test_compiled_sampler_gives_the_eager_actions(tiny_backbones):
    eager = FlowDiTPolicy(tiny_config(tiny_backbones)).eval()
    with torch.no_grad():
        for p in eager.parameters():
            p.add_(0.02 * torch.randn_like(p))
    compiled = FlowDiTPolicy(tiny_config(tiny_backbones, compile_sampler=True)).eval()
    compiled.load_state_dict(eager.state_dict())
    batch = window_batch()
    for seed in (0, 1):  # the second call replays the compiled graph
        noise = torch.randn(2, 8, 3, generator=torch.Generator().manual_seed(seed))
        a = eager.predict_action_chunk(batch, noise=noise.clone())
        b = compiled.predict_action_chunk(batch, noise=noise.clone())
        assert torch.allclose(a, b, atol=1e-4), (a - b).abs().max()
    assert compiled.model._compiled is not None


def test_the_sampler_traces_as_one_graph(tiny_backbones):
    """No graph break: on CUDA, mode reduce-overhead then records the whole DDIM loop as one CUDA graph."""
    from lerobot_flowdit import sampling

    model = FlowDiTPolicy(tiny_config(tiny_backbones)).eval().model
    steps = tuple(int(t) for t in model.sample_scheduler.timesteps)
    explained = torch._dynamo.explain(sampling.ddim)(model.dit, model.sample_scheduler, torch.randn(1, model.cond_dim),
                                                     torch.randn(1, 8, 3), steps)
    assert (explained.graph_count, explained.graph_break_count) == (1, 0), explained.break_reasons


def test_precision_options_are_checked(tiny_backbones):
    with pytest.raises(ValueError, match="encoder_dtype='fp16'"):
        tiny_config(tiny_backbones, encoder_dtype="fp16")
    with pytest.raises(ValueError, match="compile_sampler"):
        tiny_config(tiny_backbones, compile_sampler=True, inference_dtype="int8")


def test_running_standardize_learns_in_training_and_is_saved():
    from lerobot_flowdit.encoders import RunningStandardize

    torch.manual_seed(0)
    norm = RunningStandardize(4, momentum=0.5)
    data = torch.randn(256, 4) * torch.tensor([0.01, 1.0, 5.0, 0.1]) + torch.tensor([3.0, -1.0, 0.0, 10.0])
    for chunk in data.split(32):
        norm(chunk)
    out = norm.eval()(data)
    assert torch.allclose(out.mean(0), torch.zeros(4), atol=0.3)
    assert torch.allclose(out.std(0), torch.ones(4), atol=0.3)
    frozen = norm.mean.clone()
    norm(data + 100.0)  # eval mode: statistics do not move
    assert torch.equal(norm.mean, frozen)
    assert {"mean", "var", "initialised"} <= set(norm.state_dict())


def test_modality_dropout_zeroes_whole_parts_only_in_training(tiny_backbones):
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, modality_dropout=0.5))
    batch = window_batch(batch_size=16)
    flow = slice(policy.model.encoders.vision_dim, policy.model.encoders.vision_dim + 256)
    train_cond = policy.model.condition_from_window(batch)[:, flow]
    dropped = (train_cond == 0).all(dim=1)
    assert 0 < dropped.sum() < 16  # some rows lose the whole flow part, others keep it
    eval_cond = policy.eval().model.condition_from_window(batch)[:, flow]
    assert not (eval_cond == 0).all(dim=1).any()


def test_noise_samples_share_one_condition(tiny_backbones, monkeypatch):
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, num_noise_samples=4))
    calls = []
    original = policy.model.window_parts
    monkeypatch.setattr(policy.model, "window_parts", lambda b: calls.append(1) or original(b))
    seen = []
    dit_forward = policy.model.dit.forward
    monkeypatch.setattr(policy.model.dit, "forward", lambda x, t, c: seen.append(x.shape[0]) or dit_forward(x, t, c))
    loss, _ = policy.forward(window_batch(batch_size=2))
    assert torch.isfinite(loss) and len(calls) == 1 and seen == [8]


@pytest.mark.parametrize(("dx", "dy"), [(4, 0), (-6, 0), (0, 3), (2, -3)])
def test_cost_volume_peaks_at_the_true_shift(dx, dy):
    from lerobot_flowdit.encoders import CostVolume

    torch.manual_seed(0)
    cv = CostVolume(max_shift=0.125, steps=4, regions=1)
    first = torch.rand(1, 3, 48, 64)
    second = torch.roll(first, shifts=(dy, dx), dims=(-2, -1))
    scores = cv(first, second).view(5, 9)  # rows: dy in linspace(-3, 3, 5); cols: dx in linspace(-8, 8, 9)
    ys = torch.linspace(-3, 3, 5).round()
    xs = torch.linspace(-8, 8, 9).round()
    best = scores.argmax()
    near = lambda grid, v: (grid - v).abs().argmin()  # noqa: E731  (nearest grid displacement)
    assert best // 9 == near(ys, dy) and best % 9 == near(xs, dx)


def test_flow_auxiliary_loss_trains_the_flow_head(tiny_backbones):
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, flow_aux_weight=1.0))
    assert policy.model.flow_head is not None
    batch = window_batch(batch_size=2)
    loss, _ = policy.forward(batch)
    loss.backward()
    assert policy.model.flow_head.weight.grad.abs().sum() > 0
    assert FlowDiTPolicy(tiny_config(tiny_backbones, flow_aux_weight=0.0)).model.flow_head is None


@pytest.mark.parametrize("offsets", [(0, 2, 4, 6, 8), (-2, 0, 2, 4, 6, 8)])
def test_closed_loop_registration_pair_matches_window_path_and_sees_the_offset(tiny_backbones, offsets):
    """The live registration pair gives the same condition on both paths, and a displaced live view moves it."""
    from lerobot_flowdit.encoders import prepare_frames

    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, closed_loop=True, reference_offsets=offsets)).eval()
    batch = _env_batch(policy)
    video = batch[schema.REFERENCE_VIDEO]
    ref = policy.model.encode_reference(video, batch[schema.REFERENCE_LENGTH], policy.model.encode_language(batch))
    start = 5
    idx = [min(start + o, 19) for o in policy.config.reference_offsets]
    window = prepare_frames(video[:, idx], 224)
    conds = []
    for live_step in (start, start + 4):  # on the reference, then displaced along it
        live = prepare_frames(video[:, live_step], 224)
        win_batch = {**batch, schema.REFERENCE_IMAGE: window, schema.LIVE_IMAGE: live}
        expected = policy.model.condition_from_window(win_batch)
        feats = policy.model.encode_live_features(win_batch)
        got = policy.model.condition_at(ref, torch.tensor([start]), feats.vision, feats.small)
        assert torch.allclose(got, expected, atol=1e-5)
        conds.append(got)
    flow_lo = policy.model.encoders.vision_dim  # c = [goal vision | flow | obs vision | language]
    flow_hi = flow_lo + policy.config.flow_dim
    assert not torch.allclose(conds[0][:, flow_lo:flow_hi], conds[1][:, flow_lo:flow_hi], atol=1e-4)
    # Open loop stands the reference frame in for the live one: the same as a live view exactly on the reference.
    open_cond = policy.model.condition_at(ref, torch.tensor([start]), None)
    assert torch.allclose(open_cond[:, flow_lo:flow_hi], conds[0][:, flow_lo:flow_hi], atol=1e-5)
    # The registration ablation drops the displaced live pair: the flow part is open loop's again.
    policy.model.config = dataclasses.replace(policy.config, use_registration=False)
    ablated = policy.model.condition_at(ref, torch.tensor([start]), feats.vision, feats.small)
    policy.model.config = policy.config
    assert torch.allclose(ablated[:, flow_lo:flow_hi], open_cond[:, flow_lo:flow_hi], atol=1e-5)


def test_track_progress_follows_a_slower_run_and_never_goes_back():
    from lerobot_flowdit.encoders import thumbnail_descriptor
    from lerobot_flowdit.modeling_flowdit import track_progress

    frames = torch.from_numpy(toy_frames(30, shift=6)).permute(0, 3, 1, 2).float() / 255.0
    ref = thumbnail_descriptor(frames)[None]  # (1, 30, D)
    truth = [int(0.6 * t) for t in range(40)]  # the robot covers 0.6 reference frames per step
    pos, got = torch.zeros(1, dtype=torch.long), [0]
    for t in range(1, 40):
        pos = track_progress(pos, ref, ref[0, truth[t]][None], torch.tensor([30]), search=6, prior=0.02)
        got.append(int(pos))
    assert got == sorted(got)
    assert max(abs(g - tr) for g, tr in zip(got, truth, strict=True)) <= 1
    assert got[-1] == truth[-1] <= 29
    # at the end of the reference it stays there (arrival), whatever the view
    end = track_progress(torch.tensor([29]), ref, ref[0, 3][None], torch.tensor([30]), search=6, prior=0.02)
    assert int(end) == 29


def test_thumbnail_descriptor_ignores_lighting_but_not_place():
    from lerobot_flowdit.encoders import thumbnail_descriptor

    frames = torch.from_numpy(toy_frames(12, shift=8)).permute(0, 3, 1, 2).float() / 255.0
    desc = thumbnail_descriptor(frames)
    assert desc.shape == (12, 32 * 32)
    assert torch.allclose(desc.norm(dim=-1), torch.ones(12), atol=1e-5)
    darker = thumbnail_descriptor(0.5 * frames + 0.1)
    same = (desc * darker).sum(-1)
    other = (desc[:-4] * desc[4:]).sum(-1)
    assert same.min() > 0.98 and other.max() < same.min() - 0.2


def test_progress_features_and_thumbnail_tracker_in_the_policy(tiny_backbones):
    with pytest.raises(ValueError, match="progress_features"):
        FlowDiTConfig(device="cpu", progress_features="orb")
    torch.manual_seed(0)
    policy = FlowDiTPolicy(tiny_config(tiny_backbones, closed_loop=True, progress_features="thumbnail")).eval()
    batch = _env_batch(policy)
    video = batch[schema.REFERENCE_VIDEO]
    from lerobot_flowdit.encoders import prepare_frames

    positions = []
    for step in (0, 2, 4, 6, 8, 10):
        live = prepare_frames(video[:, step], 224)
        policy.select_action({**batch, schema.LIVE_IMAGE: live})
        positions.append(int(policy._position))
    assert positions == [0, 2, 4, 6, 8, 10]


def test_horizontal_offset_sign_size_and_abstention():
    from lerobot_flowdit.servo import horizontal_offset, image_band

    frames = torch.from_numpy(toy_frames(3, shift=20)).permute(0, 3, 1, 2).float() / 255.0
    bands = image_band(frames)
    # live = frame 1; frame 0's scene sits 20 px further right, frame 2's 20 px further left
    off = horizontal_offset(bands[1:2].expand(2, -1, -1), bands[[0, 2]])
    assert off[0] > 0 > off[1]
    assert torch.allclose(off.abs(), torch.full((2,), 20 / 224), atol=0.01)
    flat = torch.zeros_like(bands[:1])
    assert float(horizontal_offset(flat, bands[:1])) == 0.0  # nothing to correlate: no correction
    noise = image_band(torch.rand(1, 3, 224, 224, generator=torch.Generator().manual_seed(0)))
    assert float(horizontal_offset(noise, bands[:1])) == 0.0  # views that do not match: no correction


def test_servo_adds_the_heading_correction_in_closed_loop(tiny_backbones):
    from lerobot_flowdit.encoders import prepare_frames
    from lerobot_flowdit.servo import horizontal_offset, image_band

    with pytest.raises(ValueError, match="servo_gain"):
        FlowDiTConfig(device="cpu", servo_gain=-1.0)
    torch.manual_seed(0)
    plain = FlowDiTPolicy(tiny_config(tiny_backbones, closed_loop=True, ema_alpha=0.0, track_progress=False,
                                      servo_gain=0.0)).eval()
    servo = FlowDiTPolicy(tiny_config(tiny_backbones, closed_loop=True, ema_alpha=0.0, track_progress=False,
                                      servo_gain=2.0)).eval()
    servo.load_state_dict(plain.state_dict())
    batch = _env_batch(plain)
    video = batch[schema.REFERENCE_VIDEO]
    live = prepare_frames(video[:, 3], 224)  # the robot sees frame 3 while the clock says frame 0
    noise = torch.randn(1, 8, 3, generator=torch.Generator().manual_seed(0))
    a = plain.select_action({**batch, schema.LIVE_IMAGE: live}, noise=noise.clone())
    b = servo.select_action({**batch, schema.LIVE_IMAGE: live}, noise=noise.clone())
    expected = 2.0 * horizontal_offset(image_band(live), image_band(prepare_frames(video[:, 0], 224)))
    assert float(expected) != 0.0
    assert torch.allclose(b[:, :2], a[:, :2]) and torch.allclose(b[:, 2], (a[:, 2] + expected).clamp(-1, 1), atol=1e-5)


def test_one_frame_rule_for_dtype_range_and_layout():
    from lerobot_flowdit.encoders import prepare_frames

    unit = torch.rand(2, 4, 3, 32, 32)
    expected = prepare_frames(unit, 16)
    # The same pixels channel-last in 0..255 (as the env hands them over), channel-first in 0..255, and uint8.
    assert torch.allclose(prepare_frames((unit * 255).movedim(-3, -1), 16), expected, atol=1e-5)
    assert torch.allclose(prepare_frames(unit * 255, 16), expected, atol=1e-5)  # the scale is not guessed from layout
    assert torch.allclose(prepare_frames((unit * 255).round().to(torch.uint8), 16), expected, atol=0.05)
    for bad, message in ((torch.rand(2, 1, 8, 8), "3-channel"), (torch.rand(2, 8, 8, 4), "3-channel"),
                         (-torch.rand(1, 3, 8, 8), "give uint8"), (300 * torch.rand(1, 3, 8, 8) + 1, "give uint8")):
        with pytest.raises(ValueError, match=message):
            prepare_frames(bad, 8)
    corrupt = unit.clone()
    corrupt[0, 0, 0, 0, 0] = float("nan")
    assert prepare_frames(corrupt, 16)[0, 0].isnan().any()  # passed on, to end as a stop command


@pytest.mark.parametrize("length", [float("nan"), float("inf")])
def test_a_non_finite_reference_length_is_a_stop(policy, length):
    from lerobot_flowdit.processor_flowdit import VelocityLimitProcessorStep

    policy.reset()
    action = policy.select_action({**_env_batch(policy), schema.REFERENCE_LENGTH: torch.tensor([[length]])})
    assert torch.isnan(action).all()  # kept non-finite, so that the last processor step stops the robot
    stop = VelocityLimitProcessorStep().action(action)
    assert not stop.any() and torch.signbit(stop).all()
    policy.reset()
    assert torch.isfinite(policy.select_action(_env_batch(policy))).all()  # a real length still moves


@pytest.mark.parametrize("length", [25.0, 1e9])
def test_a_reference_length_past_the_video_is_refused(policy, length):
    policy.reset()
    with pytest.raises(ValueError, match=r"longer than the reference video's 24 frames"):
        policy.select_action({**_env_batch(policy), schema.REFERENCE_LENGTH: torch.tensor([[length]])})


def test_a_zero_length_reference_is_refused_by_the_policy_and_the_env(policy):
    from actionnav.envs.reference import resize_frames

    batch = _env_batch(policy)
    policy.reset()
    with pytest.raises(ValueError, match="length 0"):
        policy.select_action({**batch, schema.REFERENCE_LENGTH: torch.tensor([[0.0]])})
    with pytest.raises(ValueError, match="no frames"):
        resize_frames(np.zeros((0, 8, 8, 3), np.uint8), 8)
    unit = np.random.default_rng(0).random((3, 12, 12, 3), dtype=np.float32)
    np.testing.assert_array_equal(resize_frames(unit, 12), np.rint(unit * 255).astype(np.uint8))  # not cast to black
    with pytest.raises(ValueError, match="channel-first"):
        resize_frames(np.zeros((3, 3, 12, 12), np.uint8), 12)
