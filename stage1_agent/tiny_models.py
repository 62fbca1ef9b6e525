"""Tiny random models of the real Stage I classes (Wan 2.2, LTX-Video, Qwen3-VL, Qwen2.5-VL / Cosmos-Reason1).

No checkpoint can be downloaded here, so the tests and `benchmarks/gpu_smoke.py` build each model from its
config class (a word-level tokenizer, the real processor classes), save it to a folder and point the
backend at that folder: the backend's own `from_pretrained` path is what runs. Random weights write
garbage; these models exercise the code, never the quality.
"""

from __future__ import annotations

from pathlib import Path

SPECIAL = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>",
           "<|video_pad|>", "<think>", "</think>", "<answer>", "</answer>"]
CHAT_TEMPLATE = (
    "{% for m in messages %}<|im_start|>{{ m['role'] }}\n"
    "{% if m['content'] is string %}{{ m['content'] }}{% else %}{% for c in m['content'] %}"
    "{% if c['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif c['type'] == 'video' %}<|vision_start|><|video_pad|><|vision_end|>"
    "{% else %}{{ c['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
VOCAB = 256


def _word_tokenizer(path, extra: list[str] = ()):
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    words = ["<pad>", "</s>", "<unk>", *extra] + [f"w{i}" for i in range(60)] + list("abcdefghijklmnopqrstuvwxyz.,")
    tok = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<pad>", eos_token="</s>", unk_token="<unk>")
    fast.save_pretrained(path)
    return fast


def save_tiny_wan(path: Path) -> Path:
    from diffusers import AutoencoderKLWan, FlowMatchEulerDiscreteScheduler, WanImageToVideoPipeline, WanTransformer3DModel
    from transformers import UMT5Config, UMT5EncoderModel

    import torch

    torch.manual_seed(0)
    vae = AutoencoderKLWan(base_dim=3, z_dim=48, in_channels=12, out_channels=12, is_residual=True, patch_size=2,
                           latents_mean=[0.0] * 48, latents_std=[1.0] * 48, dim_mult=[1, 1, 1, 1], num_res_blocks=1,
                           scale_factor_spatial=16, scale_factor_temporal=4, temperal_downsample=[False, True, True])
    transformer = WanTransformer3DModel(patch_size=(1, 2, 2), num_attention_heads=2, attention_head_dim=12, in_channels=48,
                                        out_channels=48, text_dim=32, freq_dim=32, ffn_dim=32, num_layers=1, rope_max_seq_len=32)
    text_encoder = UMT5EncoderModel(UMT5Config(vocab_size=100, d_model=32, d_kv=8, d_ff=32, num_layers=1, num_heads=4,
                                               relative_attention_num_buckets=8, pad_token_id=0, decoder_start_token_id=0))
    tokenizer = _word_tokenizer(path / "tok")
    pipe = WanImageToVideoPipeline(tokenizer=tokenizer, text_encoder=text_encoder, vae=vae,
                                   scheduler=FlowMatchEulerDiscreteScheduler(shift=3.0), transformer=transformer,
                                   image_encoder=None, image_processor=None, expand_timesteps=True)
    pipe.save_pretrained(path / "wan")
    return path / "wan"


def save_tiny_ltx(path: Path) -> Path:
    from diffusers import AutoencoderKLLTXVideo, FlowMatchEulerDiscreteScheduler, LTXConditionPipeline, LTXVideoTransformer3DModel
    from transformers import T5Config, T5EncoderModel

    import torch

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
                                tokenizer=_word_tokenizer(path / "tok"), transformer=transformer)
    pipe.save_pretrained(path / "ltx")
    return path / "ltx"


def _chat_tokenizer():
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    words = ["[UNK]", *SPECIAL, *[chr(c) for c in range(33, 127)], "user", "assistant"]
    vocab = {w: i for i, w in enumerate(words)}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="[UNK]", eos_token="<|im_end|>", pad_token="<|endoftext|>")
    fast.add_special_tokens({"additional_special_tokens": SPECIAL})
    return fast


def _text_kwargs(tok) -> dict:
    return dict(vocab_size=VOCAB, hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                num_key_value_heads=1, max_position_embeddings=4096, eos_token_id=tok.convert_tokens_to_ids("<|im_end|>"),
                pad_token_id=tok.pad_token_id)


def _ids(tok) -> dict:
    return {k: tok.convert_tokens_to_ids(t) for k, t in (("image_token_id", "<|image_pad|>"), ("video_token_id", "<|video_pad|>"),
                                                          ("vision_start_token_id", "<|vision_start|>"),
                                                          ("vision_end_token_id", "<|vision_end|>"))}


def _save_processor(path: Path, tok, patch: int, image_cls, video_cls, processor_cls) -> None:
    """The real processor classes around `tok`, sized for images of 4 to 8 patches a side."""
    merge = 2 * patch * 2  # smallest side: two merged 2x2 patch groups
    image = image_cls(patch_size=patch, merge_size=2, temporal_patch_size=2, min_pixels=merge * merge,
                      max_pixels=4 * merge * merge)
    video = video_cls(patch_size=patch, merge_size=2, temporal_patch_size=2,
                      size={"shortest_edge": merge * merge, "longest_edge": 4 * merge * merge})
    processor_cls(image_processor=image, tokenizer=tok, video_processor=video, chat_template=CHAT_TEMPLATE).save_pretrained(path)


def save_tiny_qwen3_vl(path: Path) -> Path:
    from transformers import (Qwen2VLImageProcessor, Qwen3VLConfig, Qwen3VLForConditionalGeneration, Qwen3VLProcessor,
                              Qwen3VLVideoProcessor)

    tok = _chat_tokenizer()
    text = _text_kwargs(tok) | {"head_dim": 16, "rope_scaling": {"rope_type": "default", "mrope_section": [2, 3, 3],
                                                                 "mrope_interleaved": True}}
    vision = dict(depth=1, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32, patch_size=16,
                  spatial_merge_size=2, temporal_patch_size=2, num_position_embeddings=64, deepstack_visual_indexes=[0])
    cfg = Qwen3VLConfig(text_config=text, vision_config=vision, **_ids(tok))
    Qwen3VLForConditionalGeneration(cfg).eval().save_pretrained(path)
    _save_processor(path, tok, 16, Qwen2VLImageProcessor, Qwen3VLVideoProcessor, Qwen3VLProcessor)
    return path


def save_tiny_qwen2_5_vl(path: Path) -> Path:
    from transformers import (Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration, Qwen2_5_VLProcessor,
                              Qwen2VLImageProcessor, Qwen2VLVideoProcessor)

    tok = _chat_tokenizer()
    text = _text_kwargs(tok) | {"rope_scaling": {"type": "mrope", "mrope_section": [2, 3, 3]}}
    vision = dict(depth=1, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32, patch_size=14,
                  spatial_merge_size=2, temporal_patch_size=2, window_size=56, fullatt_block_indexes=[0])
    cfg = Qwen2_5_VLConfig(text_config=text, vision_config=vision, **_ids(tok))
    Qwen2_5_VLForConditionalGeneration(cfg).eval().save_pretrained(path)
    _save_processor(path, tok, 14, Qwen2VLImageProcessor, Qwen2VLVideoProcessor, Qwen2_5_VLProcessor)
    return path
