"""Few-step sampling by distillation: a student DiT learns to land in 1-2 DDIM steps where its teacher lands in 10.

The teacher is a trained FlowDiT checkpoint, sampled with its own DDIM schedule. The student starts from the
same checkpoint and is trained by `lerobot-train` like any run:

    lerobot-train --policy.path=TEACHER --policy.distill_teacher=TEACHER --policy.num_inference_steps=1 \\
        --policy.prediction_type=sample --policy.timestep_spacing=trailing --dataset.repo_id=... --steps=2000

Both read one condition: the teacher's encoders, flow CNN and condition statistics, frozen in the student.
From each noise draw the student's DDIM steps (differentiated through) regress the action block the
teacher's deterministic DDIM gives from the same draw: knowledge distillation of the sampler's map from
noise to actions (Luhman & Luhman, 2021). The student predicts the action block itself, since at the
noisiest timestep an epsilon prediction would be divided by sqrt(alpha_bar) ~ 5e-4. The result loads with
the same `--policy.path`, with no teacher at inference.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import torch
import torch.nn.functional as F  # noqa: N812
from diffusers.schedulers.scheduling_ddim import DDIMScheduler
from huggingface_hub import hf_hub_download
from lerobot.configs import PreTrainedConfig
from safetensors.torch import load_file
from torch import Tensor

from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.dit import ActionDiT, make_dit
from lerobot_flowdit.sampling import ddim, sample_scheduler

# Config fields that decide the condition c: the student must compute it exactly as its teacher does.
CONDITION_FIELDS = ("vision_backbone", "text_encoder", "image_size", "flow_image_size", "model_preset", "flow_dim",
                    "flow_cost_volume", "normalize_condition", "reference_offsets", "closed_loop", "live_flow",
                    "use_goal_vision", "use_goal_flow", "use_obs_vision", "use_language", "horizon")


class Student(Protocol):
    """What distillation reads of the student: a `FlowDiTModel`, which imports this module (never the reverse)."""

    config: FlowDiTConfig
    cond_dim: int
    dit: ActionDiT

    def state_dict(self) -> dict[str, Tensor]: ...


@dataclass(frozen=True)
class Teacher:
    """A frozen DiT and the DDIM schedule it was trained and evaluated with."""

    dit: ActionDiT
    scheduler: DDIMScheduler


def _checkpoint_file(path: str, name: str) -> Path:
    local = Path(path).expanduser()
    if local.is_dir():
        if not (local / name).is_file():
            raise FileNotFoundError(f"distill_teacher={path!r} has no {name}; point it at a checkpoint's "
                                    "pretrained_model folder (e.g. outputs/train/RUN/checkpoints/last/pretrained_model).")
        return local / name
    return Path(hf_hub_download(path, name))


def load_teacher(path: str, student: Student) -> Teacher:
    """The teacher checkpoint at `path` (folder or Hub id), checked to share the student's condition."""
    config = PreTrainedConfig.from_pretrained(str(_checkpoint_file(path, "config.json").parent))
    if not isinstance(config, FlowDiTConfig):
        raise ValueError(f"distill_teacher={path!r} is a {config.type!r} checkpoint; it must be a FlowDiT one.")
    differ = [f"{name}: teacher {getattr(config, name)!r}, student {getattr(student.config, name)!r}"
              for name in CONDITION_FIELDS if getattr(config, name) != getattr(student.config, name)]
    if differ:
        raise ValueError(f"the student computes its condition unlike the teacher at {path!r} ({'; '.join(differ)}); "
                         "start the student from the teacher with --policy.path=<the same checkpoint>.")
    state = load_file(_checkpoint_file(path, "model.safetensors"))
    own = student.state_dict()
    frozen = {k.removeprefix("model."): v for k, v in state.items() if not k.startswith("model.dit.")}
    changed = sorted(k for k, v in frozen.items() if k not in own or not torch.equal(own[k].cpu(), v))
    if changed:
        raise ValueError(f"the student's {', '.join(changed[:4])}{' ...' if len(changed) > 4 else ''} differ from "
                         f"the teacher at {path!r}: its condition would not be the teacher's. Start the student "
                         "from that checkpoint with --policy.path.")
    action_dim = student.dit.final.linear.out_features
    dit = make_dit(config, student.cond_dim, action_dim)
    dit.load_state_dict({k.removeprefix("model.dit."): v for k, v in state.items() if k.startswith("model.dit.")})
    dit.to(next(student.dit.parameters()).device).eval().requires_grad_(False)
    return Teacher(dit, sample_scheduler(config))


def distillation_loss(student: ActionDiT, scheduler: DDIMScheduler, teacher: Teacher, cond: Tensor, horizon: int,
                      draws: int, noise_scale: float) -> Tensor:
    """MSE between the student's and the teacher's DDIM action blocks from the same `draws` noises per condition."""
    cond = cond.repeat_interleave(draws, dim=0)
    action_dim = student.final.linear.out_features
    noise = noise_scale * torch.randn(cond.shape[0], horizon, action_dim, device=cond.device)
    with torch.no_grad():
        target = ddim(teacher.dit, teacher.scheduler, cond, noise)
    return F.mse_loss(ddim(student, scheduler, cond, noise), target)
