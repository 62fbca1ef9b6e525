"""Small randomly initialised DINOv2 and CLIP-text models saved like Hub checkpoints.

Machines without Hub access (CI, the offline demo) build these and load them through exactly the same
`from_pretrained` path as `facebook/dinov2-base` and CLIP. They are random: their features carry
image and text structure through random projections, not pretrained semantics.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tokenizers import Tokenizer, models, normalizers, pre_tokenizers, processors
from transformers import (
    CLIPTextConfig, CLIPTextModelWithProjection, CLIPVisionConfig, CLIPVisionModel, Dinov2Config, Dinov2Model,
    PreTrainedTokenizerFast,
)

SPECIAL = ["<pad>", "<unk>", "<|startoftext|>", "<|endoftext|>"]
_WORDS = """a an the to of and or then until past around toward towards into through along left right forward
backward back ahead straight turn turning walk move go drive fly rise climb descend up down stop stopping halt
at near next by beside end corridor aisle hallway door doorway table shelf shelves chair chairs box boxes pallet
wall room marker red green blue yellow orange purple white black slowly quickly carefully metres meters m one
two three four five degrees around avoid obstacle obstacles follow path keep reach approach enter exit pass
first second side center centre far close in on over under between front behind your you robot camera
""".split()


def make_tokenizer(max_length: int = 77) -> PreTrainedTokenizerFast:
    vocab = {tok: i for i, tok in enumerate(SPECIAL + sorted(set(_WORDS)))}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.normalizer = normalizers.Lowercase()
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    bos, eos = vocab["<|startoftext|>"], vocab["<|endoftext|>"]
    tok.post_processor = processors.TemplateProcessing(
        single="<|startoftext|> $A <|endoftext|>", special_tokens=[("<|startoftext|>", bos), ("<|endoftext|>", eos)]
    )
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        bos_token="<|startoftext|>",
        eos_token="<|endoftext|>",
        pad_token="<pad>",
        unk_token="<unk>",
        model_max_length=max_length,
    )


def save_tiny_backbones(root: str | Path, *, hidden: int = 32, seed: int = 0) -> tuple[Path, Path]:
    """Write a tiny DINOv2 and a tiny CLIP text model (+ tokenizer) under `root`; return both paths.

    Reuses what is already there, so repeated demo runs and test sessions pay the cost once.
    """
    root = Path(root)
    vision_dir, text_dir = root / "dinov2-tiny", root / "clip-text-tiny"
    if (vision_dir / "config.json").exists() and (text_dir / "tokenizer.json").exists():
        return vision_dir, text_dir
    torch.manual_seed(seed)
    vision = Dinov2Model(
        Dinov2Config(
            hidden_size=hidden, num_hidden_layers=2, num_attention_heads=2, intermediate_size=2 * hidden,
            image_size=224, patch_size=32,
        )
    )
    vision.save_pretrained(vision_dir)
    tokenizer = make_tokenizer()
    text = CLIPTextModelWithProjection(
        CLIPTextConfig(
            vocab_size=len(tokenizer), hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=2,
            num_attention_heads=2, projection_dim=hidden, max_position_embeddings=77,
            pad_token_id=tokenizer.pad_token_id, bos_token_id=tokenizer.bos_token_id,
            eos_token_id=tokenizer.eos_token_id,
        )
    )
    text.save_pretrained(text_dir)
    tokenizer.save_pretrained(text_dir)
    return vision_dir, text_dir


def save_tiny_clip_vision(root: str | Path, *, hidden: int = 32, image_size: int = 224, seed: int = 0) -> Path:
    """A tiny random CLIP vision tower under `root` (the vision encoder LeRobot's `multi_task_dit` loads)."""
    path = Path(root) / "clip-vision-tiny"
    if (path / "config.json").exists():
        return path
    torch.manual_seed(seed)
    CLIPVisionModel(
        CLIPVisionConfig(
            hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=2, num_attention_heads=2,
            image_size=image_size, patch_size=32, projection_dim=hidden,
        )
    ).save_pretrained(path)
    return path
