"""Stage I settings (paper defaults), loadable from YAML/JSON and overridable from the command line."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from stage1_agent.loop import LoopConfig
from stage1_agent.records import InputError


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

    def __post_init__(self) -> None:
        """Refuse settings the loop cannot use, naming the key and the fix (`InputError`: one line, exit 2)."""
        if isinstance(self.generators, str):  # `generators: egomotion` in YAML means the one-item pool
            self.generators = self.generators.split(",")
        if not isinstance(self.generators, list | tuple) or not all(isinstance(g, str) for g in self.generators):
            raise InputError(f"generators must be a list of generator names, got {self.generators!r}")
        self.generators = [g.strip() for g in self.generators if g.strip()]
        if not self.generators:
            raise InputError("no generator named: give at least one, e.g. --generator sim,egomotion")
        for key in ("vlm", "evaluator", "orchestrator"):
            if not isinstance(getattr(self, key), str) or not getattr(self, key).strip():
                raise InputError(f"{key} must be a backend name, got {getattr(self, key)!r}")
        if not isinstance(self.options, dict) or not all(isinstance(v, dict) for v in self.options.values()):
            raise InputError(f"options must map backend names to keyword dicts, got {self.options!r}")
        if not _number(self.tau) or not 0.0 <= self.tau <= 100.0:
            raise InputError(f"tau (the pass threshold on 0-100 scores) must be a number in [0, 100], got {self.tau!r}")
        if not _integer(self.k_max) or self.k_max < 1:
            raise InputError(f"k_max (iterations per task) must be a whole number of at least 1, got {self.k_max!r}")
        if not _integer(self.seed):
            raise InputError(f"seed must be a whole number, got {self.seed!r}")
        if not isinstance(self.use_long_term_memory, bool):
            raise InputError(f"use_long_term_memory must be true or false, got {self.use_long_term_memory!r}")
        for key in ("long_term_memory", "rules"):
            if getattr(self, key) is not None and not isinstance(getattr(self, key), str | Path):
                raise InputError(f"{key} must be a path, got {getattr(self, key)!r}")
        if not _number(self.veto_clearance_m) or self.veto_clearance_m < 0:
            raise InputError(f"veto_clearance_m must be a non-negative number of metres, got {self.veto_clearance_m!r}")

    def loop_config(self) -> LoopConfig:
        return LoopConfig(tau=self.tau, k_max=self.k_max, seed=self.seed,
                          use_long_term_memory=self.use_long_term_memory,
                          veto_clearance_m=self.veto_clearance_m)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Stage1Config:
        if not isinstance(data, dict):
            raise InputError(f"a Stage I config is a mapping of keys to values, got a {type(data).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise InputError(f"unknown Stage I config keys: {sorted(unknown)}; the keys are {sorted(names)}")
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> Stage1Config:
        path = Path(path)
        if not path.is_file():
            raise InputError(f"config {path}: no such file")
        try:
            text = path.read_text(encoding="utf-8")
            data = (yaml.safe_load(text) or {}) if path.suffix in (".yaml", ".yml") else json.loads(text)
        except (ValueError, yaml.YAMLError) as err:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
            raise InputError(f"config {path} does not parse ({type(err).__name__}: {err})") from None
        try:
            return cls.from_dict(data)
        except InputError as err:
            raise InputError(f"config {path}: {err}") from None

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


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
