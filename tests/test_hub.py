"""What `--policy.push_to_hub=true` would upload, stopping only at the network calls."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from huggingface_hub import ModelCard
from lerobot.configs.default import DatasetConfig
from lerobot.configs.train import TrainPipelineConfig

import lerobot.policies.pretrained as pretrained
from actionnav import schema
from lerobot_flowdit.modeling_flowdit import FlowDiTPolicy
from tests.helpers import tiny_config


class FakeApi:
    uploads: list[dict] = []

    def create_repo(self, repo_id, private=None, exist_ok=False, **kwargs):
        return type("Repo", (), {"repo_id": repo_id})()

    def upload_folder(self, repo_id, folder_path, allow_patterns=None, **kwargs):
        files = {p.name: p.read_bytes() for p in Path(folder_path).rglob("*") if p.is_file()}
        FakeApi.uploads.append({"repo_id": repo_id, "files": files})
        url = type("Url", (), {"url": f"https://example.invalid/{repo_id}"})()
        return type("Commit", (), {"repo_url": url})()


def test_push_to_hub_uploads_weights_config_and_card(tiny_backbones, tmp_path, monkeypatch):
    report = {"per_suite": {"g1/straight": {"n_episodes": 4, "SR": 75.0, "ATE_m": 0.31, "DA": 80.0}}}
    (tmp_path / "report.json").write_text(json.dumps(report))
    cfg = tiny_config(tiny_backbones, repo_id="someone/flowdit-test", eval_report=str(tmp_path / "report.json"))
    monkeypatch.setattr(ModelCard, "validate", lambda self, *a, **k: None)
    monkeypatch.setattr(pretrained, "HfApi", FakeApi)
    torch.manual_seed(0)
    policy = FlowDiTPolicy(cfg)
    train_cfg = TrainPipelineConfig(dataset=DatasetConfig(repo_id="someone/g1_sim"), policy=cfg)
    policy.push_model_to_hub(train_cfg)
    upload = FakeApi.uploads[-1]
    assert upload["repo_id"] == "someone/flowdit-test"
    assert {"model.safetensors", "config.json", "README.md", "train_config.json"} <= set(upload["files"])
    card = upload["files"]["README.md"].decode()
    assert "FlowDiT" in card and "someone/g1_sim" in card and "lerobot_policy_flowdit" in card
    assert "| g1/straight | 4 | 75.0 | 0.310 | 80.0 |" in card
    assert json.loads(upload["files"]["config.json"])["type"] == "flowdit"


def test_goal_video_dataset_push_uploads_data_meta_and_sidecar_only(toy_dataset, tmp_path, monkeypatch):
    import shutil

    from huggingface_hub import RepoCard
    from huggingface_hub.utils import filter_repo_objects
    from lerobot.datasets import lerobot_dataset

    from stage1_agent.dataset import push_goal_dataset

    _, root = toy_dataset
    local = tmp_path / "goal_videos"
    shutil.copytree(root, local)
    (local / schema.SIDECAR_FILE).write_text(json.dumps({"kind": "stage1_goal_videos"}))
    (local / "feature_cache").mkdir()
    (local / "feature_cache" / "frames.safetensors").write_bytes(b"0" * 10)
    calls: dict = {"cards": []}

    class DatasetApi:
        def create_repo(self, repo_id, **kw):
            calls["repo"] = (repo_id, kw["repo_type"], kw["private"])

        def upload_folder(self, repo_id, folder_path, allow_patterns=None, ignore_patterns=None, **kw):
            paths = [p.relative_to(folder_path).as_posix() for p in Path(folder_path).rglob("*") if p.is_file()]
            calls["files"] = set(filter_repo_objects(paths, allow_patterns=allow_patterns, ignore_patterns=ignore_patterns))

        def delete_tag(self, *a, **k):
            pass

        def create_tag(self, repo_id, tag, **kw):
            calls["tag"] = tag

    monkeypatch.setattr(lerobot_dataset, "HfApi", DatasetApi)
    monkeypatch.setattr(RepoCard, "push_to_hub", lambda self, repo_id, **kw: calls["cards"].append((repo_id, str(self))))
    push_goal_dataset(local, "someone/goal_videos", private=True)
    assert calls["repo"] == ("someone/goal_videos", "dataset", True)
    assert schema.SIDECAR_FILE in calls["files"] and "meta/info.json" in calls["files"]
    assert any(f.startswith("videos/") for f in calls["files"]) and any(f.startswith("data/") for f in calls["files"])
    assert not any(f.startswith("feature_cache/") for f in calls["files"])
    assert calls["cards"] and "goal-videos" in calls["cards"][0][1]
    with pytest.raises(ValueError, match="repo-id"):
        push_goal_dataset(local, "local/goal_videos")
