"""Shared fixtures: tiny local backbones and a tiny navigation LeRobotDataset, built once per session."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# The fuzz suite's budget: bounded in CI (examples per test), larger on demand with HYPOTHESIS_PROFILE=deep.
settings.register_profile("ci", max_examples=100, deadline=None, print_blob=True)
settings.register_profile("deep", max_examples=2000, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

from tests.helpers import write_toy_dataset  # noqa: E402


@pytest.fixture(scope="session")
def tiny_backbones(tmp_path_factory):
    from lerobot_flowdit.tiny_backbones import save_tiny_backbones

    return save_tiny_backbones(tmp_path_factory.mktemp("backbones"))


@pytest.fixture(scope="session")
def toy_dataset(tmp_path_factory):
    """(repo_id, root) of a 3-episode dataset with the navigation schema."""
    root = tmp_path_factory.mktemp("toy") / "toy_nav"
    write_toy_dataset(root, episodes=3, frames=16)
    return "local/toy_nav", root
