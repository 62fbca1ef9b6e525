"""benchmarks/deploy_preset.py: the deploy preset retrains the study's own run with only its inference fields changed."""

from __future__ import annotations

import json

import pytest

from benchmarks import deploy_preset
from benchmarks.bench_flowdit import DEPLOY_RECIPE, deploy_settings


def _study(tmp_path, preset: str = "small"):
    folder = tmp_path / "pretrained_model"
    folder.mkdir()
    (folder / "train_config.json").write_text(json.dumps({"steps": 1600, "policy": {"model_preset": preset}}))
    return folder


def test_deploy_flags_start_from_the_study_config_and_set_the_recipe_fields(tmp_path):
    study = _study(tmp_path)
    flags, steps = deploy_preset.deploy_train_args(study, {"use_obs_vision": True})
    assert steps == 1600 and flags[0] == f"--config_path={study / 'train_config.json'}"
    _, settings = deploy_settings("cpu")
    for key, value in {**settings, "use_obs_vision": True}.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        assert f"--policy.{key}={text}" in flags
    assert "--policy.use_obs_vision=false" not in flags  # the variant's value replaces the recipe's


def test_a_study_with_another_dit_is_refused(tmp_path):
    with pytest.raises(ValueError, match="model_preset='paper'"):
        deploy_preset.deploy_train_args(_study(tmp_path, "paper"))


@pytest.mark.parametrize(("text", "expected"), [
    ("live_dinov2=use_obs_vision:true", ("live_dinov2", {"use_obs_vision": True})),
    ("px98=image_size:98,encoder_dtype:float32", ("px98", {"image_size": 98, "encoder_dtype": "float32"})),
])
def test_variants_parse(text, expected):
    assert deploy_preset.parse_variant(text) == expected


@pytest.mark.parametrize("text", ["use_obs_vision:true", "name=", "name=use_obs_vision", "bad name=a:1"])
def test_malformed_variants_name_the_form(text):
    with pytest.raises(ValueError, match="NAME=FIELD:VALUE"):
        deploy_preset.parse_variant(text)


@pytest.mark.parametrize("recipe", ["deploy_cpu.json", "pretrain_recon.json", "finetune_g1.json"])
def test_training_recipes_parse_as_lerobot_train_configs(recipe):
    """What `lerobot-train --config_path=configs/RECIPE` reads: a FlowDiT policy with the recipe's fields."""
    import draccus
    from lerobot.configs.train import TrainPipelineConfig

    import lerobot_policy_flowdit  # noqa: F401  (registers the flowdit policy type)
    from lerobot_flowdit.configuration_flowdit import FlowDiTConfig

    path = DEPLOY_RECIPE.parent / recipe
    cfg = draccus.parse(TrainPipelineConfig, config_path=str(path), args=[])
    assert isinstance(cfg.policy, FlowDiTConfig)
    for key, value in json.loads(path.read_text())["policy"].items():
        if key not in ("type", "pretrained_path"):
            assert getattr(cfg.policy, key) == value, key
