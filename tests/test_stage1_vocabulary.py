"""One failure-mode vocabulary: the table's marks match the code that emits the modes, every mode an edit
targets is emitted by some judge, every emitted mode survives the VLM reply parser, and each edit's own
`applicable` picks the candidates the orchestrators' old if-chain picked."""

from __future__ import annotations

import ast
import importlib.util
import json
from pathlib import Path

import pytest

from stage1_agent.failure_modes import ARRIVAL, METRIC, TABLE, emitted_by
from stage1_agent.intent import parse_instruction
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules
from stage1_agent.orchestrators.candidates import allowed
from stage1_agent.records import SCORE_KEYS, MotionPlan, Prompt, Task
from stage1_agent.refinements import CATALOGUE, Refinement
from stage1_agent.replies import FAILURE_MODES, parse_judge_reply

NAMES = {m.name for m in TABLE}
EVALUATOR_DIR = Path(__file__).parents[1] / "stage1_agent" / "evaluators"
EVALUATORS = sorted(f"evaluators.{p.stem}" for p in EVALUATOR_DIR.glob("*.py") if p.stem != "__init__")
CHECKED = sorted(set(EVALUATORS) | {e for m in TABLE for e in m.emitters})


def _named_modes(module: str) -> set[str]:
    """The table's names written as string literals in a module's source: the modes it emits."""
    spec = importlib.util.find_spec(f"stage1_agent.{module}")
    assert spec is not None and spec.origin, module
    tree = ast.parse(Path(spec.origin).read_text())
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and n.value in NAMES}


def _reply(*modes: str) -> str:
    return "<answer>" + json.dumps({"PA": 50, "PP": 60, "VQ": 70, "failure_modes": list(modes)}) + "</answer>"


def test_the_table_names_each_mode_once_on_a_score_axis() -> None:
    assert len(NAMES) == len(TABLE)
    assert all(m.axis in SCORE_KEYS and (m.penalty is None or m.penalty > 0.0) for m in TABLE)
    assert FAILURE_MODES == tuple(m.name for m in TABLE if m.judged)  # the parser reads the table


@pytest.mark.parametrize("module", CHECKED)
def test_the_tables_emitter_marks_match_the_source(module: str) -> None:
    assert _named_modes(module) == emitted_by(module)


def test_every_mode_a_refinement_targets_is_emitted_by_some_judge() -> None:
    offline = set().union(*(emitted_by(m) for m in CHECKED))
    targeted = {mode for ref in CATALOGUE for mode in ref.modes}
    assert targeted <= offline | set(FAILURE_MODES), targeted - offline - set(FAILURE_MODES)
    assert {"yaw_rate_limit", "insufficient_motion"}.isdisjoint(targeted)  # targeted once, emitted by nothing


def test_a_refinement_cannot_target_a_mode_outside_the_table() -> None:
    with pytest.raises(ValueError, match="yaw_rate_limit"):
        Refinement("x", ("PP",), ("yaw_rate_limit",), lambda p, it: p)


def test_every_mode_the_judges_emit_parses_from_a_vlm_reply() -> None:
    for mode in sorted(emitted_by(METRIC) | emitted_by(ARRIVAL)):
        assert parse_judge_reply(_reply(mode.replace("_", " ").upper())).critique.failure_modes == [mode]
    unseen = [m.name for m in TABLE if not m.judged]  # facts a VLM cannot see are not taken from its reply
    assert unseen and parse_judge_reply(_reply(*unseen)).critique.failure_modes == []


CONDITIONAL = ("fix_turn_direction", "fix_translation", "turn_more", "turn_less", "add_stop", "longer_path",
               "shorter_path", "route_around", "wide_berth", "shift_goal_left", "shift_goal_right", "keep_side", "spread_turn",
               "no_lateral")


@pytest.mark.parametrize(("instruction", "embodiment", "motion", "expected"), [
    ("Turn left 90 degrees", "g1",
     MotionPlan(forward=0.0, turn_deg=90.0, goal_forward_m=0.0, goal_left_m=0.0),
     ["turn_more", "turn_less", "add_stop", "spread_turn"]),  # a turn in place: no route to scale or shift
    ("Turn left 90 degrees", "g1", MotionPlan(forward=0.0, turn_deg=-90.0, turn_phase="throughout"),
     ["fix_turn_direction", "turn_more", "turn_less", "add_stop", "longer_path", "shorter_path"]),
    ("Walk to the red door and stop", "g1", MotionPlan(goal_forward_m=4.0, goal_left_m=0.5),
     ["add_stop", "longer_path", "shorter_path", "route_around", "wide_berth", "shift_goal_left", "shift_goal_right"]),
    ("Walk forward three meters", "wheeled", MotionPlan(lateral=0.3, turn_deg=20.0),
     ["fix_turn_direction", "fix_translation", "turn_more", "turn_less", "add_stop", "longer_path",
      "shorter_path", "spread_turn", "no_lateral"]),
    ("Stay where you are", "drone", MotionPlan(forward=0.0, distance_m=0.0), ["add_stop"]),
    ("Go around the pallet on the left and stop", "g1", MotionPlan(goal_forward_m=5.0, goal_left_m=0.0),
     ["add_stop", "longer_path", "shorter_path", "route_around", "wide_berth", "shift_goal_left", "shift_goal_right",
      "keep_side"]),
])
def test_each_edit_says_when_it_applies(instruction: str, embodiment: str, motion: MotionPlan,
                                        expected: list[str]) -> None:
    task, intent = Task("t", instruction, embodiment), parse_instruction(instruction)
    prompt = Prompt("x", motion=motion)
    applies = [r.key for r in CATALOGUE if r.applicable(prompt, task, intent)]
    assert [k for k in applies if k in CONDITIONAL] == expected
    assert set(applies) >= {r.key for r in CATALOGUE} - set(CONDITIONAL)  # the rest always change something


def test_allowed_offers_the_applicable_edits_aimed_at_the_bottleneck() -> None:
    task = Task("t", "Walk to the red door and stop", "g1")
    prompt = Prompt("x", motion=MotionPlan(goal_forward_m=4.0, goal_left_m=0.5))
    memory = MemoryView(load_rules(), LongTermMemory(None), ShortTermMemory())
    keys = [r.key for r in allowed(task, prompt, "PA", memory, parse_instruction(task.instruction))]
    assert keys == ["add_stop", "longer_path", "shorter_path", "route_around", "wide_berth", "shift_goal_left",
                    "shift_goal_right", "emphasise_motion", "stop_earlier", "reseed"]
