"""Shared fixtures: tiny local backbones and a tiny navigation LeRobotDataset, built once per session."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")
# Tests (and the commands they start) never write into the user's Hugging Face cache: a fresh one per session,
# set before anything imports huggingface_hub or lerobot (both read these at import).
_HF_HOME = tempfile.mkdtemp(prefix="actionagent_tests_hf_")
atexit.register(shutil.rmtree, _HF_HOME, ignore_errors=True)
os.environ["HF_HOME"] = _HF_HOME
os.environ["HF_LEROBOT_HOME"] = os.path.join(_HF_HOME, "lerobot")
os.environ.pop("HF_DATASETS_CACHE", None)
os.environ.pop("HUGGINGFACE_HUB_CACHE", None)
os.environ.pop("HF_HUB_CACHE", None)

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# The fuzz suite's budget: bounded and derandomised in CI (the same cases every run), larger and random on demand
# with HYPOTHESIS_PROFILE=deep.
settings.register_profile("ci", max_examples=100, deadline=None, print_blob=True, derandomize=True)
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
