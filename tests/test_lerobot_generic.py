"""LeRobot's generic policy contract (its `tests/policies/test_policies.py`), held to by our plugin policies.

LeRobot runs those checks on its in-tree policies only; lerobot-train, lerobot-eval and the Hub tooling
assume the same of any plugin policy, so the checks are restated here for `flowdit` (and `nav_replay`).
Configs keep their defaults except the frozen encoders, which are the tiny local ones (no Hub here).
"""

import copy
import inspect

import pytest
import torch
from lerobot.configs import FeatureType
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import (
    get_policy_class,
    make_policy,
    make_policy_config,
    make_pre_post_processors,
)
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE
from lerobot.utils.feature_utils import dataset_to_policy_features

import lerobot_policy_flowdit  # noqa: F401  (registers the plugin's policies, as LeRobot's discovery does)
from actionnav import schema
from tests.helpers import window_batch


def lerobot_dummy_features() -> dict[str, dict]:
    """LeRobot's dummy dataset (one 84x84 camera, six motors) plus the reference camera FlowDiT needs."""
    camera = {"shape": (84, 84, 3), "names": ["height", "width", "channels"], "info": None, "dtype": "video"}
    motors = {"dtype": "float32", "shape": (6,), "names": [f"motor_{i}" for i in range(6)]}
    return {f"{OBS_IMAGES}.laptop": camera, schema.REFERENCE_IMAGE: dict(camera), ACTION: motors,
            OBS_STATE: dict(motors)}


FEATURE_SETS = {"lerobot_dummy": lerobot_dummy_features, "actionnav": schema.dataset_features}


def default_flowdit(backbones, dataset_features: dict[str, dict]):
    """`make_policy_config("flowdit")` with its defaults; features split from a dataset's the LeRobot way."""
    vision, text = backbones
    cfg = make_policy_config("flowdit", vision_backbone=str(vision), text_encoder=str(text), device="cpu")
    features = dataset_to_policy_features(dataset_features)
    cfg.output_features = {k: ft for k, ft in features.items() if ft.type is FeatureType.ACTION}
    cfg.input_features = {k: ft for k, ft in features.items() if k not in cfg.output_features}
    return cfg


def assert_same_batch(batch: dict, expected: dict) -> None:
    assert set(batch) == set(expected)
    for key, value in batch.items():
        want = expected[key]
        assert torch.equal(value, want) if isinstance(value, torch.Tensor) else value == want, key


@pytest.mark.parametrize("name", ["flowdit", "nav_replay"])
def test_get_policy_and_config_classes(name):
    """LeRobot resolves the policy class by name and reads `__init__`'s `config` annotation as a class."""
    policy_cls = get_policy_class(name)
    cfg = make_policy_config(name, device="cpu")
    assert policy_cls.name == name
    assert policy_cls.config_class is type(cfg)
    assert issubclass(type(cfg), inspect.signature(policy_cls.__init__).parameters["config"].annotation)


@pytest.mark.parametrize("features", FEATURE_SETS)
def test_policy_defaults(tiny_backbones, features):
    """The default config builds a policy on any dataset with a reference camera, LeRobot's dummy one too."""
    cfg = default_flowdit(tiny_backbones, FEATURE_SETS[features]())
    cfg.validate_features()
    assert isinstance(get_policy_class("flowdit")(cfg), PreTrainedPolicy)


@pytest.mark.parametrize("features", FEATURE_SETS)
def test_save_and_load_pretrained(tiny_backbones, tmp_path, features):
    """Identical weights and buffers after the round trip, with or without the config passed in, and the
    same actions for the same seed and input."""
    cfg = default_flowdit(tiny_backbones, FEATURE_SETS[features]())
    policy_cls = get_policy_class("flowdit")
    torch.manual_seed(0)
    policy = policy_cls(cfg).to(cfg.device)
    with torch.no_grad():  # off adaLN-Zero's zero output layer, or every load would give the same actions
        for p in policy.parameters():
            p.add_(0.01 * torch.randn_like(p))
    policy.save_pretrained(tmp_path)
    batch = window_batch()
    policy.eval()
    torch.manual_seed(1)
    expected = policy.predict_action_chunk(batch)
    assert expected.shape == (2, cfg.horizon, cfg.output_features[ACTION].shape[0])
    for loaded in (policy_cls.from_pretrained(tmp_path, config=cfg), policy_cls.from_pretrained(tmp_path)):
        torch.testing.assert_close(list(policy.parameters()), list(loaded.parameters()), rtol=0, atol=0)
        torch.testing.assert_close(policy.state_dict(), loaded.state_dict(), rtol=0, atol=0)
        torch.manual_seed(1)
        assert torch.equal(loaded.predict_action_chunk(batch), expected)


def test_processors_round_trip_through_lerobots_factory(tiny_backbones, tmp_path):
    """LeRobot finds `make_flowdit_pre_post_processors` by name; saved pipelines reload to the same output."""
    cfg = default_flowdit(tiny_backbones, schema.dataset_features())
    stats = {ACTION: {"min": torch.tensor([-0.5, -0.2, -1.0]), "max": torch.tensor([1.0, 0.2, 1.0])}}
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    pre2, post2 = make_pre_post_processors(cfg, pretrained_path=str(tmp_path))
    raw = {schema.REFERENCE_IMAGE: torch.rand(1, 5, 3, 96, 128), ACTION: torch.tensor([[-0.5, 0.2, 0.0]]),
           "task": "walk toward the table"}
    assert_same_batch(pre2(dict(raw)), pre(dict(raw)))
    command = torch.tensor([[-1.0, 1.0, 0.3]])
    assert torch.equal(post(command), post2(command))


def test_make_policy_from_dataset_meta_trains_and_acts_without_mutating_inputs(toy_dataset, tiny_backbones):
    """LeRobot's `test_policy` on our dataset: `make_policy` from its metadata, a training forward pass and
    `select_action`, neither of which may change the batch it is given."""
    repo_id, root = toy_dataset
    vision, text = tiny_backbones
    cfg = make_policy_config("flowdit", vision_backbone=str(vision), text_encoder=str(text), device="cpu",
                             model_preset="tiny", flow_image_size=32, num_noise_samples=2)
    meta = LeRobotDataset(repo_id, root=root).meta
    policy = make_policy(cfg, ds_meta=meta)
    assert isinstance(policy, PreTrainedPolicy)
    assert schema.REFERENCE_IMAGE in cfg.input_features and ACTION in cfg.output_features
    dataset = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    batch = pre(next(iter(torch.utils.data.DataLoader(dataset, batch_size=2, num_workers=0))))
    before = copy.deepcopy(batch)
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and info["loss"] == loss.item()
    assert_same_batch(batch, before)
    policy.eval()
    policy.reset()
    action = policy.select_action(batch)
    assert action.shape == (2, 3) and action.abs().max() <= cfg.action_limit
    assert_same_batch(batch, before)
