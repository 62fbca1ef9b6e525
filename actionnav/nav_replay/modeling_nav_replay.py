"""Scripted nav policies: nothing to learn, the same LeRobot plumbing as a trained one."""

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

from actionnav.nav_replay.configuration_nav_replay import NavReplayConfig
from actionnav.schema import EXPERT_ACTION



class NavReplayPolicy(PreTrainedPolicy):
    config_class = NavReplayConfig
    name = "nav_replay"

    def __init__(self, config: NavReplayConfig, **kwargs) -> None:
        super().__init__(config)
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._rng = torch.Generator().manual_seed(self.config.seed)

    def get_optim_params(self) -> list:
        return []

    def forward(self, batch: dict[str, Tensor]):
        raise NotImplementedError("nav_replay is scripted: there is nothing to train")

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        if self.config.mode == "random":
            b = next(v for v in batch.values() if isinstance(v, Tensor)).shape[0]
            return torch.rand(b, 3, generator=self._rng) * 2 - 1
        if EXPERT_ACTION not in batch:
            raise KeyError(f"{EXPERT_ACTION!r} is missing: evaluate with --env.expose_expert_action=true")
        return batch[EXPERT_ACTION].float()

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch)[:, None]
