"""Model-backed backends end to end on tiny random models built here from config classes, saved to a
temp dir and loaded back through the same `from_pretrained`-by-name code path the real models use."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")


def _tiny_tokenizer(path, extra: list[str] = ()):
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    words = ["<pad>", "</s>", "<unk>", *extra] + [f"w{i}" for i in range(60)] + list("abcdefghijklmnopqrstuvwxyz.,")
    tok = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<pad>", eos_token="</s>", unk_token="<unk>")
    fast.save_pretrained(path)
    return fast


def _tiny_wan(path):
    from diffusers import AutoencoderKLWan, FlowMatchEulerDiscreteScheduler, WanImageToVideoPipeline, WanTransformer3DModel
    from transformers import UMT5Config, UMT5EncoderModel

    torch.manual_seed(0)
    vae = AutoencoderKLWan(base_dim=3, z_dim=48, in_channels=12, out_channels=12, is_residual=True, patch_size=2,
                           latents_mean=[0.0] * 48, latents_std=[1.0] * 48, dim_mult=[1, 1, 1, 1], num_res_blocks=1,
                           scale_factor_spatial=16, scale_factor_temporal=4, temperal_downsample=[False, True, True])
    transformer = WanTransformer3DModel(patch_size=(1, 2, 2), num_attention_heads=2, attention_head_dim=12, in_channels=48,
                                        out_channels=48, text_dim=32, freq_dim=32, ffn_dim=32, num_layers=1, rope_max_seq_len=32)
    text_encoder = UMT5EncoderModel(UMT5Config(vocab_size=100, d_model=32, d_kv=8, d_ff=32, num_layers=1, num_heads=4,
                                               relative_attention_num_buckets=8, pad_token_id=0, decoder_start_token_id=0))
    tokenizer = _tiny_tokenizer(path / "tok")
    pipe = WanImageToVideoPipeline(tokenizer=tokenizer, text_encoder=text_encoder, vae=vae,
                                   scheduler=FlowMatchEulerDiscreteScheduler(shift=3.0), transformer=transformer,
                                   image_encoder=None, image_processor=None, expand_timesteps=True)
    pipe.save_pretrained(path / "wan")
    return path / "wan"


def test_wan_generator_end_to_end_on_a_tiny_pipeline(tmp_path):
    from stage1_agent.generators.wan import WanGenerator
    from stage1_agent.records import Prompt, Task
    from stage1_agent.synthetic import render_room

    model_dir = _tiny_wan(tmp_path)
    gen = WanGenerator(model_id=str(model_dir), num_frames=7, fps=24, height=40, width=40, num_inference_steps=2,
                       device="cpu", max_sequence_length=16)
    assert gen.num_frames % 4 == 1 and gen.height % 32 == 0
    task = Task("w", "Walk forward", "g1", image=render_room(0, (64, 64)))
    video = gen.generate(task, Prompt("the camera walks forward", negative="flicker"), seed=0)
    assert video.frames.dtype == np.uint8 and video.frames.shape == (gen.num_frames, gen.height, gen.width, 3)
    again = gen.generate(task, Prompt("the camera walks forward", negative="flicker"), seed=0)
    assert np.array_equal(video.frames, again.frames)  # seeded
    assert video.info["conditioned_on"] == ["first_image"]
    # A TI2V pipeline (expand_timesteps) ignores last_image: a goal-image task is not routed to it, never dropped.
    goal_task = Task("g", "Walk to the door", "g1", image=render_room(0, (64, 64)), goal_image=render_room(3, (64, 64)))
    assert gen.first_frame_only and not gen.supports(goal_task)
    with pytest.raises(ValueError, match="ignore the goal image"):
        gen.generate(goal_task, Prompt("walk"), seed=0)


def _tiny_ltx(path):
    from diffusers import AutoencoderKLLTXVideo, FlowMatchEulerDiscreteScheduler, LTXConditionPipeline, LTXVideoTransformer3DModel
    from transformers import T5Config, T5EncoderModel

    torch.manual_seed(0)
    vae = AutoencoderKLLTXVideo(in_channels=3, out_channels=3, latent_channels=8, block_out_channels=(8, 8, 8, 8),
                                decoder_block_out_channels=(8, 8, 8, 8), layers_per_block=(1, 1, 1, 1, 1),
                                decoder_layers_per_block=(1, 1, 1, 1, 1), spatio_temporal_scaling=(True, True, False, False),
                                decoder_spatio_temporal_scaling=(True, True, False, False),
                                decoder_inject_noise=(False, False, False, False, False), upsample_residual=(False, False, False, False),
                                upsample_factor=(1, 1, 1, 1), timestep_conditioning=False, patch_size=1, patch_size_t=1,
                                encoder_causal=True, decoder_causal=False)
    vae.use_framewise_encoding = False
    vae.use_framewise_decoding = False
    transformer = LTXVideoTransformer3DModel(in_channels=8, out_channels=8, patch_size=1, patch_size_t=1, num_attention_heads=4,
                                             attention_head_dim=8, cross_attention_dim=32, num_layers=1, caption_channels=32)
    text_encoder = T5EncoderModel(T5Config(vocab_size=100, d_model=32, d_kv=8, d_ff=32, num_layers=1, num_heads=4,
                                           relative_attention_num_buckets=8, pad_token_id=0, decoder_start_token_id=0))
    # Configured like the LTX-Video checkpoints' scheduler_config.json (0.9.0 / 0.9.1 ship dynamic shifting on).
    scheduler = FlowMatchEulerDiscreteScheduler(base_image_seq_len=1024, base_shift=0.95, max_image_seq_len=4096, max_shift=2.05,
                                                num_train_timesteps=1000, shift=1.0, shift_terminal=0.1,
                                                use_dynamic_shifting=True)
    pipe = LTXConditionPipeline(scheduler=scheduler, vae=vae, text_encoder=text_encoder,
                                tokenizer=_tiny_tokenizer(path / "tok"), transformer=transformer)
    pipe.save_pretrained(path / "ltx")
    return path / "ltx"


def test_ltx_generator_keyframe_interpolation_on_a_tiny_pipeline(tmp_path):
    from stage1_agent.generators.ltx import LTXGenerator
    from stage1_agent.records import Prompt, Task
    from stage1_agent.synthetic import render_room

    gen = LTXGenerator(model_id=str(_tiny_ltx(tmp_path)), num_frames=10, height=40, width=40, num_inference_steps=2,
                       device="cpu", max_sequence_length=16)
    assert gen.num_frames == 9 and (gen.height, gen.width) == (32, 32)
    task = Task("d", "Fly forward", "drone", image=render_room(1, (64, 64)), goal_image=render_room(2, (64, 64)))
    video = gen.generate(task, Prompt("the camera flies forward"), seed=0)  # no "mu must be passed"
    assert video.frames.shape == (9, 32, 32, 3) and video.info["keyframes"] == 2
    assert video.info["conditioned_on"] == ["first_image", "goal_image"]
    assert not gen.pipeline().scheduler.config.use_dynamic_shifting
