"""Config of the scripted nav policies (`--policy.type=nav_replay`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig

MODES = ("expert", "random")


@PreTrainedConfig.register_subclass("nav_replay")
@dataclass
class NavReplayConfig(PreTrainedConfig):
    """mode "expert" replays `observation.expert_action` (the env's expert command for this step, given
    with `--env.expose_expert_action=true`); mode "random" draws uniform commands in [-1, 1]."""

    mode: str = "expert"
    seed: int = 0
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {k: NormalizationMode.IDENTITY for k in ("VISUAL", "STATE", "ACTION")}
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mode not in MODES:
            raise ValueError(f"mode={self.mode!r}: choose one of {MODES}.")

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig()

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        return None

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
