"""What `--policy.push_to_hub=true` would upload, stopping only at the network calls."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from huggingface_hub import ModelCard
from lerobot.configs.default import DatasetConfig
from lerobot.configs.train import TrainPipelineConfig

import lerobot.policies.pretrained as pretrained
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
