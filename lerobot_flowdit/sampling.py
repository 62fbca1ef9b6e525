"""FlowDiT's noise schedules and its DDIM sampler, shared by inference, training and distillation."""

from __future__ import annotations

import torch
from diffusers.schedulers.scheduling_ddim import DDIMScheduler
from diffusers.schedulers.scheduling_ddpm import DDPMScheduler
from torch import Tensor

from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.dit import ActionDiT


def _schedule(config: FlowDiTConfig) -> dict:
    return dict(num_train_timesteps=config.num_train_timesteps, beta_start=config.beta_start,
                beta_end=config.beta_end, beta_schedule=config.beta_schedule, clip_sample=config.clip_sample,
                clip_sample_range=config.clip_sample_range, prediction_type=config.prediction_type)


def train_scheduler(config: FlowDiTConfig) -> DDPMScheduler:
    return DDPMScheduler(**_schedule(config))


def sample_scheduler(config: FlowDiTConfig) -> DDIMScheduler:
    """DDIM with the config's steps and their spacing over the training timesteps."""
    scheduler = DDIMScheduler(**_schedule(config), timestep_spacing=config.timestep_spacing)
    scheduler.set_timesteps(config.num_inference_steps)
    return scheduler


def ddim(dit: ActionDiT, scheduler: DDIMScheduler, cond: Tensor, noise: Tensor,
         steps: tuple[int, ...] | None = None) -> Tensor:
    """Deterministic DDIM from `noise` (B, H, A) to an action block under `cond` (B, C).

    Differentiable (distillation trains through it); the adaLN modulations of all steps are computed
    in one batched pass up front, since they depend on (c, t) alone. `steps` (the scheduler's timesteps as
    Python ints, default) lets `torch.compile` trace the loop as one graph: the scheduler branches on
    the timestep, which a tensor timestep would turn into a graph break per step.
    """
    b = cond.shape[0]
    steps = tuple(int(t) for t in scheduler.timesteps) if steps is None else steps
    timesteps = torch.tensor(steps, device=cond.device)
    n = len(steps)
    cond_emb = dit.embed_condition(cond)  # (B, D)
    mods = dit.modulations(cond_emb.repeat(n, 1), timesteps.repeat_interleave(b))
    mods = [m.view(n, b, *m.shape[1:]) for m in mods]  # each (S, B, 6|2, D)
    x = noise
    for k, t in enumerate(steps):
        out = dit.denoise(x.to(cond_emb.dtype), [m[k] for m in mods]).float()
        x = scheduler.step(out, t, x).prev_sample
    return x
