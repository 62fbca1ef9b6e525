"""Diffusion transformer over action tokens with adaLN-Zero conditioning (DiT, Peebles & Xie 2023)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from lerobot_flowdit.configuration_flowdit import FlowDiTConfig


def modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    """Affine LayerNorm modulation; shift/scale are (B, D) and broadcast over tokens."""
    return x * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


class TimestepEmbedder(nn.Module):
    """Sinusoidal embedding of the diffusion step followed by a two-layer MLP."""

    def __init__(self, hidden_dim: int, frequency_dim: int = 256) -> None:
        super().__init__()
        self.frequency_dim = frequency_dim
        self.mlp = nn.Sequential(
            nn.Linear(frequency_dim, hidden_dim), nn.SiLU(), nn.Linear(hidden_dim, hidden_dim)
        )

    def forward(self, t: Tensor) -> Tensor:
        half = self.frequency_dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
        args = t.float()[:, None] * freqs[None]  # (N, half)
        emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)  # (N, frequency_dim)
        weight = self.mlp[0].weight  # a method, not a tensor, once quantized (those layers take fp32)
        return self.mlp(emb.to(weight.dtype) if isinstance(weight, Tensor) else emb)  # bf16 weights: bf16 input


class SelfAttention(nn.Module):
    """Multi-head self-attention over the H action tokens (fused QKV, PyTorch SDPA kernel)."""

    def __init__(self, hidden_dim: int, n_heads: int, dropout: float) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.dropout = dropout
        self.qkv = nn.Linear(hidden_dim, 3 * hidden_dim)
        self.proj = nn.Linear(hidden_dim, hidden_dim)

    def forward(self, x: Tensor) -> Tensor:
        b, h, d = x.shape
        q, k, v = self.qkv(x).view(b, h, 3, self.n_heads, d // self.n_heads).permute(2, 0, 3, 1, 4)  # (B, heads, H, d_h)
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        return self.proj(out.transpose(1, 2).reshape(b, h, d))


class DiTBlock(nn.Module):
    """Pre-norm transformer block whose LayerNorms are modulated (shift, scale, gate) by the condition.

    This is the FSDP wrap unit: one block holds a self-contained slice of the parameters.
    """

    def __init__(self, hidden_dim: int, n_heads: int, mlp_ratio: float, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        self.attn = SelfAttention(hidden_dim, n_heads, dropout)
        self.norm2 = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        mlp_dim = int(hidden_dim * mlp_ratio)
        self.mlp = nn.Sequential(
            nn.Linear(hidden_dim, mlp_dim), nn.GELU(approximate="tanh"), nn.Dropout(dropout),
            nn.Linear(mlp_dim, hidden_dim),
        )
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden_dim, 6 * hidden_dim))

    def modulation(self, y: Tensor) -> Tensor:
        """(N, D) condition+timestep embedding -> (N, 6, D) shift/scale/gate for attention and MLP."""
        return self.adaLN_modulation(y).unflatten(-1, (6, -1))

    def forward(self, x: Tensor, mod: Tensor) -> Tensor:
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = mod.unbind(1)  # each (B, D)
        h = modulate(self.norm1(x), shift_a, scale_a)  # (B, H, D)
        x = x + gate_a.unsqueeze(1) * self.attn(h)
        h = modulate(self.norm2(x), shift_m, scale_m)
        return x + gate_m.unsqueeze(1) * self.mlp(h)


class FinalLayer(nn.Module):
    """Modulated LayerNorm and a linear read-out to the action dimension."""

    def __init__(self, hidden_dim: int, out_dim: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        self.linear = nn.Linear(hidden_dim, out_dim)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden_dim, 2 * hidden_dim))

    def modulation(self, y: Tensor) -> Tensor:
        return self.adaLN_modulation(y).unflatten(-1, (2, -1))  # (N, 2, D)

    def forward(self, x: Tensor, mod: Tensor) -> Tensor:
        shift, scale = mod.unbind(1)
        return self.linear(modulate(self.norm(x), shift, scale))


class ActionDiT(nn.Module):
    """epsilon_theta(a_t, t, c): one token per action step, condition injected only through adaLN-Zero.

    The modulations depend on (c, t) alone, so `modulations` can be computed for every DDIM step
    at once and `denoise` then touches only the token path.
    """

    def __init__(
        self,
        action_dim: int,
        horizon: int,
        cond_dim: int,
        hidden_dim: int,
        n_layers: int,
        n_heads: int,
        mlp_ratio: float = 4.0,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.action_in = nn.Linear(action_dim, hidden_dim)
        self.pos_embed = nn.Parameter(torch.zeros(1, horizon, hidden_dim))
        self.t_embed = TimestepEmbedder(hidden_dim)
        self.cond_embed = nn.Linear(cond_dim, hidden_dim)
        self.blocks = nn.ModuleList(DiTBlock(hidden_dim, n_heads, mlp_ratio, dropout) for _ in range(n_layers))
        self.final = FinalLayer(hidden_dim, action_dim)
        self._init_weights()

    def _init_weights(self) -> None:
        """Xavier for linear layers; zero for every adaLN output and the read-out.

        Zero adaLN gates make each block start as the identity (adaLN-Zero), and a zero read-out makes
        the initial noise prediction 0, which keeps early training stable.
        """
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.pos_embed, std=0.02)
        for layer in (*self.t_embed.mlp, self.cond_embed):
            if isinstance(layer, nn.Linear):
                nn.init.normal_(layer.weight, std=0.02)
        for block in self.blocks:
            nn.init.zeros_(block.adaLN_modulation[-1].weight)
            nn.init.zeros_(block.adaLN_modulation[-1].bias)
        nn.init.zeros_(self.final.adaLN_modulation[-1].weight)
        nn.init.zeros_(self.final.adaLN_modulation[-1].bias)
        nn.init.zeros_(self.final.linear.weight)
        nn.init.zeros_(self.final.linear.bias)

    def embed_condition(self, cond: Tensor) -> Tensor:
        return self.cond_embed(cond)  # (B, cond_dim) -> (B, D)

    def modulations(self, cond_emb: Tensor, t: Tensor) -> list[Tensor]:
        """Per-layer modulation tensors (N, 6|2, D) for embedded conditions and timesteps of length N."""
        y = cond_emb + self.t_embed(t)  # (N, D)
        return [block.modulation(y) for block in self.blocks] + [self.final.modulation(y)]

    def denoise(self, noisy_actions: Tensor, mods: list[Tensor]) -> Tensor:
        x = self.action_in(noisy_actions) + self.pos_embed  # (B, H, D)
        for block, mod in zip(self.blocks, mods[:-1], strict=True):
            x = block(x, mod)
        return self.final(x, mods[-1])  # (B, H, action_dim)

    def forward(self, noisy_actions: Tensor, t: Tensor, cond: Tensor) -> Tensor:
        return self.denoise(noisy_actions, self.modulations(self.embed_condition(cond), t))


def make_dit(config: FlowDiTConfig, cond_dim: int, action_dim: int = 3) -> ActionDiT:
    """The action DiT of a FlowDiT config (the policy's, a distillation teacher's, parameter accounting)."""
    return ActionDiT(
        action_dim=action_dim, horizon=config.horizon, cond_dim=cond_dim, hidden_dim=config.hidden_dim,
        n_layers=config.n_layers, n_heads=config.n_heads, mlp_ratio=config.mlp_ratio, dropout=config.dropout,
    )
