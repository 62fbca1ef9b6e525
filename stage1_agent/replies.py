"""Parsing and validating what models write: JSON objects only, checked field by field.

A model's words are data: they are parsed into typed values with ranges, or rejected. Nothing in a
reply is evaluated or executed.
"""

from __future__ import annotations

import json
import re
from typing import Any

from stage1_agent.failure_modes import JUDGED
from stage1_agent.records import SCORE_KEYS, Critique, Evaluation, MotionPlan, Scores

FAILURE_MODES = JUDGED  # the modes a VLM judge is offered, and the only ones kept from its reply

RUBRIC = """You are a strict judge of first-person robot navigation videos.
Instruction given to the robot: "{instruction}" (embodiment: {embodiment}).
Score the video from 0 to 100 on:
- PA (prompt adherence): does the camera's ego-motion do what the instruction says (direction, turn side and size, stopping)?
- PP (physical plausibility): no passing through objects, no collisions, motion within a {embodiment}'s limits, real parallax (not a zoom), stops before obstacles.
- VQ (visual quality): temporally coherent, no flicker, no warping, sharp.
Name the failure modes you see, chosen from: {modes}.
Think inside <think>...</think>, then answer inside <answer>...</answer> with only a JSON object:
{{"PA": <0-100>, "PP": <0-100>, "VQ": <0-100>, "failure_modes": [...], "critique": "<one sentence>"}}"""


def first_json_object(text: str) -> dict[str, Any] | None:
    """The first balanced {...} that parses as a JSON object (code fences and prose around it are ignored)."""
    for start in (m.start() for m in re.finditer(r"\{", text)):
        depth, in_str, esc = 0, False, False
        for i in range(start, len(text)):
            ch = text[i]
            if in_str:
                esc = (ch == "\\") and not esc
                if ch == '"' and not esc:
                    in_str = False
                continue
            if ch == '"':
                in_str = True
            elif ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
                if depth == 0:
                    try:
                        obj = json.loads(text[start:i + 1])
                    except json.JSONDecodeError:
                        break
                    return obj if isinstance(obj, dict) else None
    return None


def _score(value: Any) -> tuple[float | None, float]:
    """(score as written, the scale it names: 100 unless written "x/10")."""
    if isinstance(value, bool):
        return None, 100.0
    scale = 100.0
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*(?:/\s*(100|10))?\s*", value)
        if m and m.group(2) == "10":
            scale = 10.0
        value = float(m.group(1)) if m else None
    if isinstance(value, (int, float)) and 0.0 <= float(value) <= scale:
        return float(value), scale
    return None, scale


def _answer_text(text: str) -> str | None:
    """The part of a reply that holds the verdict: inside <answer>, else outside any <think> block; None when
    the reply is reasoning that was cut off (an unclosed <think> and no answer), which holds no verdict."""
    answer = re.search(r"<answer>(.*?)(?:</answer>|$)", text, flags=re.S | re.I)
    if answer:
        return answer.group(1)
    if re.search(r"<think>", text, flags=re.I) and not re.search(r"</think>", text, flags=re.I):
        return None
    return re.sub(r"<think>.*?</think>", "", text, flags=re.S | re.I)


def _missing(why: str, text: str) -> Evaluation:
    return Evaluation(scores=None, critique=Critique(["evaluator_missing"], why), raw=text[:2000])


def parse_judge_reply(text: str) -> Evaluation:
    """Tolerant reader of `<think>..</think><answer>{json}</answer>` (or bare JSON, or `PA: 80` lines).

    Anything without three in-range 0-100 scores is a missing verdict, never a default score: reasoning cut
    off before its answer holds none (its text is never mined for numbers), and scores on a 0-10 scale are
    rescaled only when the reply says so ("8/10"); three scores all at most 10 otherwise are ambiguous and
    missing. Failure modes are matched in any case and with hyphens or spaces for underscores."""
    body = _answer_text(text)
    if body is None:
        return _missing("judge reasoning was cut off before its answer (raise max_new_tokens)", text)
    obj = first_json_object(body) or {}
    parsed = {k: _score(obj.get(k, obj.get(k.lower()))) for k in SCORE_KEYS}
    for key in SCORE_KEYS:
        if parsed[key][0] is None:
            m = re.search(rf"\b{key}\b\s*[:=]\s*(\d+(?:\.\d+)?(?:\s*/\s*(?:100|10)\b)?)", body)
            parsed[key] = _score(m.group(1)) if m else (None, 100.0)
    if any(v is None for v, _ in parsed.values()):
        return _missing("unparseable judge reply", text)
    tens = [scale == 10.0 for _, scale in parsed.values()]
    if any(tens) and not all(tens):
        return _missing("judge mixed 0-10 and 0-100 scores", text)
    values = {k: v * (100.0 / scale) for k, (v, scale) in parsed.items()}
    if not any(tens) and max(values.values()) <= 10.0 and max(values.values()) > 0.0:
        return _missing("scores all at most 10 look like a 0-10 scale; the rubric asks for 0-100", text)
    raw_modes = obj.get("failure_modes", [])
    modes = [re.sub(r"[\s-]+", "_", str(m).strip().lower()) for m in raw_modes] if isinstance(raw_modes, list) else []
    modes = [m for m in modes if m in FAILURE_MODES]
    notes = str(obj.get("critique", ""))[:500]
    return Evaluation(scores=Scores(values["PA"], values["PP"], values["VQ"]), critique=Critique(modes, notes), raw=text[:2000])


PROMPT_REQUEST = """{rules}

Task: write the video-generation prompt for a first-person {embodiment} clip that starts at the given first image.
Instruction: "{instruction}". Generator: {generator}.
Describe ONLY the ego-motion relative to the first image (direction, turns, speed, stopping, camera dynamics);
never describe or add scene content. Known-good negative phrases: {negatives}.
Reply with only a JSON object with keys:
"prompt" (string), "negative_prompt" (string), "motion": {{"forward": -1..1, "lateral": -1..1, "turn_deg": -360..360 (+ = left),
"turn_phase": "start"|"middle"|"end"|"throughout", "climb_m": -3..3, "distance_m": 0..30, "speed_scale": 0.2..2, "stop": true|false,
"camera": "steady"|"smooth"|"handheld"}}"""

_RANGES = {"forward": (-1, 1), "lateral": (-1, 1), "turn_deg": (-360, 360), "climb_m": (-3, 3), "distance_m": (0, 30), "speed_scale": (0.2, 2)}


def parse_prompt_reply(text: str, default: MotionPlan) -> tuple[str, str, MotionPlan]:
    """Validated (prompt, negative, motion plan); raises ValueError on anything malformed or out of range."""
    obj = first_json_object(text)
    if obj is None or not isinstance(obj.get("prompt"), str) or not obj["prompt"].strip():
        raise ValueError("reply is not a JSON object with a non-empty 'prompt'")
    negative = obj.get("negative_prompt", "")
    if not isinstance(negative, str):
        raise ValueError("'negative_prompt' must be a string")
    motion = obj.get("motion", {})
    if not isinstance(motion, dict):
        raise ValueError("'motion' must be an object")
    changes: dict[str, Any] = {}
    for key, (lo, hi) in _RANGES.items():
        if key in motion:
            v = motion[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= float(v) <= hi:
                raise ValueError(f"motion.{key}={v!r} outside [{lo}, {hi}]")
            changes[key] = float(v)
    if "turn_phase" in motion:
        if motion["turn_phase"] not in ("start", "middle", "end", "throughout"):
            raise ValueError("bad motion.turn_phase")
        changes["turn_phase"] = motion["turn_phase"]
    if "camera" in motion:
        if motion["camera"] not in ("steady", "smooth", "handheld"):
            raise ValueError("bad motion.camera")
        changes["camera"] = motion["camera"]
    if "stop" in motion:
        if not isinstance(motion["stop"], bool):
            raise ValueError("motion.stop must be true/false")
        changes["stop"] = motion["stop"]
    return obj["prompt"].strip()[:2000], negative.strip()[:1000], default.with_(**changes)


ORCHESTRATOR_REQUEST = """{rules}

The last candidate video for "{instruction}" ({embodiment}) scored {scores}; the bottleneck is {bottleneck}.
Judge critique: failure modes {modes}; notes: {notes}.
Refinements already tried (do not repeat failed ones): {tried}.
Choose exactly one refinement from this list: {options}.
Reply with only a JSON object: {{"refinement": "<one of the list>", "reason": "<short>"}}"""


def parse_choice_reply(text: str, options: list[str]) -> str:
    obj = first_json_object(text)
    choice = obj.get("refinement") if obj else None
    if not isinstance(choice, str) or choice not in options:
        raise ValueError(f"refinement {choice!r} is not one of the offered options")
    return choice
