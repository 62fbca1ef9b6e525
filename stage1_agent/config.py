"""Stage I settings (paper defaults), loadable from YAML/JSON and overridable from the command line."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, field, fields, replace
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
    veto_clearance_m: float = 0.005  # with metric-oracle: rehearsal clearance (m) that, like a collision, blocks acceptance

    def loop_config(self) -> LoopConfig:
        return LoopConfig(tau=self.tau, k_max=self.k_max, seed=self.seed,
                          use_long_term_memory=self.use_long_term_memory,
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

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> Stage1Config:
        """The `--config` file (else the defaults) with the flags of `add_backend_args` that were given."""
        cfg = cls.load(args.config) if args.config else cls()
        changes: dict[str, Any] = {}
        if args.generator:
            names = (g.strip() for item in args.generator for g in item.split(","))
            changes["generators"] = [g for g in names if g]
        for key in ("vlm", "evaluator", "orchestrator", "tau", "seed", "k_max"):
            if getattr(args, key) is not None:
                changes[key] = getattr(args, key)
        if args.memory is not None:
            changes["long_term_memory"] = str(args.memory)
        if args.no_memory:
            changes["use_long_term_memory"] = False
        return replace(cfg, **changes)

    def options_for(self, name: str, role: str) -> dict[str, Any]:
        """Backend kwargs: `options["<role>:<name>"]` wins over `options["<name>"]` (openai is in 3 roles)."""
        return dict(self.options.get(f"{role}:{name}", self.options.get(name, {})))


def add_backend_args(p: argparse.ArgumentParser) -> None:
    """The flags every command that runs the loop shares (read back by `Stage1Config.from_args`)."""
    p.add_argument("--config", type=Path, help="Stage I YAML/JSON config (configs/stage1.yaml)")
    p.add_argument("--generator", action="append",
                   help="generator name(s) forming the pool (repeat or comma-separate)")
    p.add_argument("--vlm")
    p.add_argument("--evaluator")
    p.add_argument("--orchestrator")
    p.add_argument("--tau", type=float)
    p.add_argument("--k-max", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--memory", type=Path, help="long-term memory file (default <out>/long_term_memory.json)")
    p.add_argument("--no-memory", action="store_true", help="start every task from an empty long-term memory")
