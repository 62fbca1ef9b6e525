"""Trainable-parameter accounting for FlowDiT presets (no encoder weights needed)."""

from __future__ import annotations

from torch import nn

from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.encoders import ConditionNorm, FlowEncoder
from lerobot_flowdit.modeling_flowdit import make_dit


def _count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def parameter_table(config: FlowDiTConfig, vision_dim: int = 768, text_dim: int = 512) -> dict[str, int]:
    """Trainable parameters per part for backbones of the given widths (DINOv2-base, CLIP B/32 by default).

    Builds the learned modules exactly as FlowDiTModel does, so the counts are those of a real policy.
    """
    flow = FlowEncoder(config.flow_channels, config.flow_dim, config.flow_cost_volume, config.live_flow)
    dit = make_dit(config, cond_dim=2 * vision_dim + config.flow_dim + text_dim)
    norm = _count(ConditionNorm(vision_dim, config.flow_dim, text_dim)) if config.normalize_condition else 0
    table = {
        "flow CNN": _count(flow),
        "condition + timestep embedding": _count(dit.cond_embed) + _count(dit.t_embed) + norm,
        "DiT blocks": _count(dit.blocks),
        "action in/out + positions": _count(dit.action_in) + _count(dit.final) + dit.pos_embed.numel(),
    }
    table["total trainable"] = sum(table.values())
    table["condition dim"] = 2 * vision_dim + config.flow_dim + text_dim
    return table


def format_table(table: dict[str, int]) -> str:
    rows = [f"| {name} | {value / 1e6:.2f}M |" if name != "condition dim" else f"| {name} | {value} |"
            for name, value in table.items()]
    return "\n".join(["| part | parameters |", "|---|---|", *rows])
