"""Backends chosen by name, like diffusers' pipeline mapping.

The tables map a name to "module:Class" and import lazily, so choosing the offline backends never
imports torch/diffusers/transformers. They are constants, not mutable registries: nothing registers
at import time, so there is no global state to leak between runs or tests.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from stage1_agent.records import InputError

GENERATORS: Mapping[str, str] = MappingProxyType({
    "wan2.2": "stage1_agent.generators.wan:WanGenerator",
    "ltx": "stage1_agent.generators.ltx:LTXGenerator",
    "sim": "stage1_agent.generators.sim:SimRehearsalGenerator",
    "sim-oracle": "stage1_agent.generators.sim:OracleMapRehearsalGenerator",
    "sim-oracle-goal": "stage1_agent.generators.sim:OracleGoalRehearsalGenerator",
    "egomotion": "stage1_agent.generators.egomotion:EgoMotionGenerator",
})
VLMS: Mapping[str, str] = MappingProxyType({
    "qwen3-vl": "stage1_agent.vlms.qwen3_vl:Qwen3VLPrompter",
    "openai": "stage1_agent.vlms.openai:OpenAIPrompter",
    "template": "stage1_agent.vlms.template:TemplatePrompter",
})
EVALUATORS: Mapping[str, str] = MappingProxyType({
    "cosmos-reason1": "stage1_agent.evaluators.cosmos_reason1:CosmosReason1Evaluator",
    "openai": "stage1_agent.evaluators.openai:OpenAIEvaluator",
    "metric": "stage1_agent.evaluators.metric:MetricEvaluator",
    "metric-oracle": "stage1_agent.evaluators.metric:OracleMetricEvaluator",
})
ORCHESTRATORS: Mapping[str, str] = MappingProxyType({
    "openai": "stage1_agent.orchestrators.openai:OpenAIOrchestrator",
    "rule": "stage1_agent.orchestrators.rule:RuleOrchestrator",
})
ROLES: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "generator": GENERATORS, "vlm": VLMS, "evaluator": EVALUATORS, "orchestrator": ORCHESTRATORS,
})


class UnknownBackend(InputError, KeyError):
    """A backend name no registry table holds."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


def resolve(role: str, name: str) -> type:
    """The backend class registered for `name` in `role`; a clear error lists the valid names."""
    table = ROLES[role]
    if name not in table:
        raise UnknownBackend(f"unknown {role} {name!r}; choose from {sorted(table)}")
    module_name, _, cls_name = table[name].partition(":")
    return getattr(importlib.import_module(module_name), cls_name)


def build(role: str, name: str, options: Mapping[str, Any] | None = None) -> Any:
    """Instantiate a backend with its options (keyword arguments from config)."""
    return resolve(role, name)(**dict(options or {}))
