"""Pre/post-processing pipelines of FlowDiT (LeRobot looks up `make_flowdit_pre_post_processors`)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    ObservationProcessorStep,
    PolicyAction,
    PolicyActionProcessorStep,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    TokenizerProcessorStep,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from lerobot.utils.constants import OBS_IMAGES

from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from lerobot_flowdit.encoders import prepare_frames

logger = logging.getLogger(__name__)


@ProcessorStepRegistry.register(name="flowdit_backbone_images")
@dataclass
class BackboneImageProcessorStep(ObservationProcessorStep):
    """Resize every camera frame (or frame window) to the backbone's size and ImageNet-normalise it."""

    image_size: int = 224

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        out = dict(observation)
        for key, value in observation.items():
            if key.startswith(f"{OBS_IMAGES}.") and isinstance(value, torch.Tensor) and not key.endswith("_is_pad"):
                out[key] = prepare_frames(value, self.image_size)
        return out

    def get_config(self) -> dict[str, Any]:
        return {"image_size": self.image_size}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        obs = features.get(PipelineFeatureType.OBSERVATION, {})
        for key, ft in obs.items():
            if key.startswith(f"{OBS_IMAGES}."):
                obs[key] = PolicyFeature(type=ft.type, shape=(3, self.image_size, self.image_size))
        return features


@ProcessorStepRegistry.register(name="flowdit_velocity_limit")
@dataclass
class VelocityLimitProcessorStep(PolicyActionProcessorStep):
    """Last line of defence before the robot: finite commands inside the embodiment's bounds.

    It runs after unnormalisation, in the robot's units, so a command with any non-finite value becomes
    a stop there, with a warning. That stop is written as -0.0 on every axis: zero velocity for any consumer,
    and a mark the `actionnav` env counts (`nonfinite_stops` in its episode metrics).
    """

    low: float = -1.0
    high: float = 1.0

    def action(self, action: PolicyAction) -> PolicyAction:
        bad = ~torch.isfinite(action).all(dim=-1, keepdim=True)
        if bool(bad.any()):
            logger.warning("%d non-finite velocity command(s): the robot is told to stop", int(bad.sum()))
        return action.masked_fill(bad, -0.0).clamp(self.low, self.high)

    def get_config(self) -> dict[str, Any]:
        return {"low": self.low, "high": self.high}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def make_flowdit_pre_post_processors(
    config: FlowDiTConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> batch -> tokenise (CLIP) -> backbone images -> device -> normalise; and back.

    Actions are min-max normalised to [-1, 1] for the diffusion model and unnormalised after it.
    The rename and device steps stay in the pipeline because lerobot-eval overrides them.
    """
    steps = make_default_policy_processor_steps(config, dataset_stats)
    input_steps = [
        steps.rename_observations,
        steps.add_batch_dim,
        TokenizerProcessorStep(
            tokenizer_name=config.text_encoder,
            max_length=config.tokenizer_max_length,
            padding="max_length",
            truncation=True,
        ),
        BackboneImageProcessorStep(image_size=config.image_size),
        steps.to_device,
        steps.normalize,
    ]
    output_steps = [steps.unnormalize, VelocityLimitProcessorStep(), steps.to_cpu]
    return make_policy_processor_pipelines(input_steps=input_steps, output_steps=output_steps)
