"""The same sim tasks asked in other words: a task file for `action-agent experiment --tasks`.

    .venv/bin/python benchmarks/stage1_wordings.py --split val --out outputs/wordings_val.jsonl
    .venv/bin/action-agent experiment --tasks outputs/wordings_val.jsonl --agentic-only --out outputs/s1_val_words
    .venv/bin/python benchmarks/stage1_table.py val=outputs/s1_val_words

Each suite instruction is rewritten by phrase rules that the task generator never uses (other verbs; "take a
left", "hang a right", "make a left turn"; "halt once you are roughly two metres past it"; "without moving, rotate to your right
until ..."), one alternative per rule drawn with `--seed`. Scene, start and goal stay the task's, so the run's
sim truth is comparable with the suite's own run task for task. Instructions no rule matches keep their words
and are written anyway (the table counts every task); `--changed-only` leaves them out.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from actionnav.envs.tasks import SPLITS, make_task_suite

# (pattern, alternatives); applied in order, each to the instruction as the rules before it left it.
TURNING = (
    (r"^stay in place and turn (left|right) to look at (.+?)\.$",
     ["Without moving, rotate to your {1} until {2} is in view.", "Keep your feet where they are and turn to the {1} to see {2}."]),
    (r"^turn (left|right) toward (.+?) and hold still\.$",
     ["Turn to your {1} toward {2} without walking.", "Stay where you are and turn to the {1} to face {2}."]),
    (r"^rotate (left|right) until you face (.+?)\.$",
     ["Spin {1} on the spot until you are facing {2}.", "Pivot to the {1} until {2} is in front of you."]),
    (r"^turn around to face (.+?)\.$", ["Turn round and look at {1}.", "Turn around on the spot so that you face {1}."]),
    (r"^turn around until (.+?) is in front of you\.$", ["Turn round until you see {1} straight ahead."]),
    (r"^face (.+?) behind you\.$", ["Look behind you at {1}.", "Turn back to face {1}, which is behind you."]),
)
MOVING = (
    (r"^(?:walk|go|head|move) (?=toward|forward|straight|directly|ahead|past|around|to )",
     ["Proceed ", "Make your way ", "Travel "]),
    (r"\bturn (left|right) and then turn (left|right)\b", ["take a {1}, then another {2}", "make a {1} turn and then a {2} turn"]),
    (r"\bturn (left|right) on the way\b", ["take a {1} along the way", "make a {1} turn on your way"]),
    (r"; you will need to turn (left|right)\.$", [", taking a {1} on the way.", "; you'll have to hang a {1}."]),
    (r", turn (left|right), and stop at\b", [", hang a {1} and stop at", ", take a {1}, then halt at"]),
    (r"\bbank (left|right)\b", ["swing {1}"]),
    (r"\band stop about ([\d.]+) m beyond it\.$",
     ["and halt once you are roughly {spoken} metres past it.", "and stop some {1} metres on its far side.",
      "and stop {1}m behind it."]),
    (r"\bon about ([\d.]+) m beyond it, then stop\.$", ["on until you are {spoken} metres past it, then halt."]),
    (r"^avoid (.+?) and ", ["Keep clear of {1} and "]),
    (r"\bin a straight line and stop there\.$", ["without turning and stop there."]),
    (r"\bstraight ahead until you reach\b", ["forward until you get to"]),
)

_SPOKEN = {"1": "one", "1.5": "one and a half", "2": "two", "2.5": "two and a half", "3": "three"}


def reword(instruction: str, moving: bool, rng: np.random.Generator) -> str:
    """`instruction` with each matching rule's phrase replaced by one of its alternatives."""
    text = instruction.strip()
    for pattern, options in (MOVING if moving else TURNING):
        m = re.search(pattern, text, flags=re.IGNORECASE)
        if m is None:
            continue
        choice = options[int(rng.integers(len(options)))]
        spoken = _SPOKEN.get(m.group(1), m.group(1)) if m.groups() else ""
        text = text[:m.start()] + choice.format(m.group(0), *m.groups(), spoken=spoken) + text[m.end():]
    return text[0].upper() + text[1:]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--embodiment", default="g1")
    ap.add_argument("--split", default="val", choices=SPLITS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--changed-only", action="store_true")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = []
    for task in make_task_suite(args.embodiment, args.split):
        words = reword(task.instruction, task.category != "turning", rng)
        if words != task.instruction or not args.changed_only:
            rows.append({"sim_task": task.task_id, "instruction": words, "was": task.instruction})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    changed = sum(r["instruction"] != r["was"] for r in rows)
    print(f"{len(rows)} tasks ({changed} reworded) -> {args.out}")


if __name__ == "__main__":
    main()
