"""Stage I settings (paper defaults), loadable from YAML/JSON and overridable from the command line."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from stage1_agent.loop import LoopConfig


@dataclass
class Stage1Config:
    generators: list[str] = field(default_factory=lambda: ["sim", "egomotion"])  # the model pool
    vlm: str = "template"
    evaluator: str = "metric"
    orchestrator: str = "rule"
    options: dict[str, dict[str, Any]] = field(default_factory=dict)  # backend name -> constructor kwargs
    tau: float = 80.0
    k_max: int = 5
    seed: int = 0
    use_long_term_memory: bool = True
    long_term_memory: str | None = None  # path; default <out>/long_term_memory.json
    rules: str | None = None  # path to a rules.md replacing the shipped one
    veto_clearance_m: float = 0.005  # rehearsal clearance (m) below which, like a collision, acceptance is blocked

    def loop_config(self) -> LoopConfig:
        return LoopConfig(tau=self.tau, k_max=self.k_max, seed=self.seed, use_long_term_memory=self.use_long_term_memory,
                          veto_clearance_m=self.veto_clearance_m)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Stage1Config:
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown Stage I config keys: {sorted(unknown)}")
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> Stage1Config:
        text = Path(path).read_text(encoding="utf-8")
        if str(path).endswith((".yaml", ".yml")):
            import yaml

            data = yaml.safe_load(text) or {}
        else:
            data = json.loads(text)
        return cls.from_dict(data)

    def options_for(self, name: str, role: str) -> dict[str, Any]:
        """Backend kwargs: `options["<role>:<name>"]` wins over `options["<name>"]` (openai is in 3 roles)."""
        return dict(self.options.get(f"{role}:{name}", self.options.get(name, {})))
