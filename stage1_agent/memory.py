"""The three memories of Algorithm 1: static rules, persistent long-term memory, per-task short-term one."""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from actionnav.files import atomic_write_json, locked
from stage1_agent.records import InputError, TaskOutcome

LTM_VERSION = 2  # the format this code writes; a file of a newer one is refused, not misread
READABLE_VERSIONS = (1, 2)  # v1 files lack the failure-mode tables; they start empty
# The file's schema: {"version": int, "tasks": int, <section>: nested objects}, each section keyed as below.
# Every leaf is a count or a sum of counts (shards merge by addition), except calibration's signed log sums.
SECTIONS: dict[str, str] = {
    "pairings": "embodiment / generator / {attempts, passes}",
    "strategies": "'emb/kind/generator' / edit / {tries, wins}",
    "negatives": "embodiment / negative-prompt phrase / count",
    "fixes": "embodiment / failure mode / edit / {tries, wins}",
    "incidence": "'emb' or 'emb/kind' / failure mode, or '_tasks' / count",
    "primed": "embodiment / edit / {tries, wins}",
    "first_attempts": "embodiment / {tries, wins}",
    "calibration": "calibration scope / quantity / {sum_log, sum_sq, n, n_up, n_down}",
    "outcomes": "'emb/kind' or 'emb' / leading failure mode / edit / {tries, wins}",
    "recovery": "'emb[/kind[/method]]' / state / {tasks, rescued}",
}


def load_rules(path: str | Path | None = None) -> str:
    """The constitution (`rules.md`): shipped in the package, loaded on every run; a path overrides it."""
    if path is not None:
        return Path(path).read_text(encoding="utf-8")
    return resources.files("stage1_agent").joinpath("rules.md").read_text(encoding="utf-8")


def _empty() -> dict[str, Any]:
    return {"version": LTM_VERSION, **{name: {} for name in SECTIONS}, "tasks": 0}


def _add_counts(into: dict[str, Any], delta: dict[str, Any]) -> None:
    """Sum nested count dicts in place: merging is addition, so shard order never matters. `into` never
    takes a reference to a dict of `delta`, so one delta may hold the same table twice."""
    for key, value in delta.items():
        if isinstance(value, dict):
            _add_counts(into.setdefault(key, {}), value)
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            into[key] = into.get(key, 0) + value
        else:
            into[key] = value


SIGNED_LEAVES = ("sum_log",)  # calibration's log-ratio sums; every other number is a count or a sum of counts
PARTS = (("attempts", "passes"), ("tries", "wins"), ("tasks", "rescued"), ("n", "n_up"), ("n", "n_down"))  # part <= whole


def _schema_problem(data: dict[str, Any]) -> str | None:
    """What is wrong with a memory file's sections and numbers (None when nothing is)."""
    for key, value in data.items():
        if key == "version":
            continue
        if key == "tasks":
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                return f"'tasks' must be a non-negative integer, not {value!r}"
        elif key not in SECTIONS:
            return f"unknown section {key!r}"
        elif not isinstance(value, dict):
            return f"section {key!r} must be an object, not {type(value).__name__}"
        else:
            problem = _leaf_problem(value, key)
            if problem:
                return problem
    return None


def _leaf_problem(node: dict[str, Any], where: str) -> str | None:
    for key, value in node.items():
        at = f"{where}.{key}"
        if isinstance(value, dict):
            problem = _leaf_problem(value, at)
            if problem:
                return problem
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            if not np.isfinite(value):
                return f"{at} is {value}"
            if value < 0 and key not in SIGNED_LEAVES:
                return f"{at} is a negative count ({value})"
    for whole, part in PARTS:
        counts = node.get(whole), node.get(part)
        if all(isinstance(c, int | float) for c in counts) and counts[1] > counts[0]:
            return f"{where}.{part} ({counts[1]}) is more than {where}.{whole} ({counts[0]})"
    return None


def _read_json(path: Path) -> dict[str, Any]:
    if not path.exists():
        return _empty()
    away = "fix or move the file away (a new one starts empty)"
    try:
        text = path.read_text(encoding="utf-8")
        data = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        what = "is empty" if not path.read_bytes().strip() else f"is not valid JSON (truncated?): {err}"
        raise InputError(f"long-term memory {path} {what}; {away}") from None
    version = data.get("version") if isinstance(data, dict) else None
    if isinstance(version, int) and not isinstance(version, bool) and version > LTM_VERSION:
        raise InputError(f"long-term memory {path} has format version {version}, newer than this code reads "
                         f"(up to {LTM_VERSION}): update stage1_agent, or give another memory file")
    if version not in READABLE_VERSIONS:
        raise InputError(f"long-term memory {path} is not a memory file (an object with 'version' "
                         f"{' or '.join(map(str, READABLE_VERSIONS))} and its sections); {away}")
    problem = _schema_problem(data)
    if problem:
        raise InputError(f"long-term memory {path}: {problem}; {away}")
    base = _empty()
    _add_counts(base, {k: v for k, v in data.items() if k != "version"})
    base["version"] = LTM_VERSION
    return base




def _tally(rows) -> dict[str, Any]:
    """(failure mode, edit, won) rows -> {mode: {edit: {"tries": n, "wins": k}}}."""
    table: dict[str, Any] = {}
    for mode, edit, won in rows:
        cell = table.setdefault(mode, {}).setdefault(edit, {"tries": 0, "wins": 0})
        cell["tries"] += 1
        cell["wins"] += int(won)
    return table

CALIBRATION_SIGN_EPS = 0.01  # |log(accepted / estimated)| above this counts as a correction in a direction


class LongTermMemory:
    """Counts of what worked, across tasks and runs: generator/embodiment pairings, negative-prompt
    templates, and recovery strategies (refinements that led to acceptance) per embodiment/task kind.

    Strategies keyed by task kind only transfer to tasks of the same kind, so memory also keeps what
    generalises: which edit removed which named failure mode (`fixes`, per embodiment), how often each
    failure mode shows up on first attempts (`incidence`, per embodiment and per embodiment/kind), and
    how first attempts that memory primed turned out (`primed`), so a priming that stops paying off
    is dropped again; and for every refinement, whether it raised the bottleneck of a clip led by a
    given failure mode (`outcomes`, per embodiment/kind), so edits that never help are not tried again;
    first attempts memory left alone (`first_attempts`), the rate a priming has to beat; and which states
    (iterations used, the best clip's leading failure mode, after a rejected refinement) tasks went
    through and whether they were accepted in the end (`recovery`), so a known dead end is not pursued.

    Everything is a count, and a process only ever adds its own delta on `flush`, after re-reading the
    file under a lock: concurrent suite shards sharing one file lose nothing, and the temp-file +
    `os.replace` write means a crash leaves either the old or the new file, never a torn one.
    `path=None` keeps it in memory only (the "no memory" ablation uses a fresh one per task).
    """

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = None if path is None else Path(path)
        self._base = _read_json(self.path) if self.path is not None else _empty()
        self._delta: dict[str, Any] = {}
        self._merged: dict[str, Any] | None = None  # base + delta, built on the first read after a write

    # -- reading -------------------------------------------------------------------------------
    def _view(self) -> dict[str, Any]:
        """Base + delta, shared by the readers below (none of which changes it): priming reads memory
        many times per task, so it is merged once per write, not once per read."""
        if self._merged is None:
            self._merged = copy.deepcopy(self._base)
            _add_counts(self._merged, self._delta)
        return self._merged

    def snapshot(self) -> dict[str, Any]:
        """Everything memory holds, as the file would (a copy: the caller may change it)."""
        return copy.deepcopy(self._view())

    def generator_stats(self, embodiment: str) -> dict[str, tuple[int, int]]:
        """generator -> (passes, attempts) for this embodiment."""
        pairs = self._view()["pairings"].get(embodiment, {})
        return {g: (int(v.get("passes", 0)), int(v.get("attempts", 0))) for g, v in pairs.items()}

    def strategies(self, embodiment: str, kind: str, generator: str) -> list[tuple[str, int, int]]:
        """Recovery strategies for (embodiment, kind, generator): (refinement, wins, tries), best first."""
        table = self._view()["strategies"].get(f"{embodiment}/{kind}/{generator}", {})
        rows = [(k, int(v.get("wins", 0)), int(v.get("tries", 0))) for k, v in table.items()]
        return sorted(rows, key=lambda r: (-r[1] / max(r[2], 1), -r[1], r[0]))

    def fixes(self, embodiment: str | None, mode: str) -> dict[str, tuple[int, int]]:
        """edit -> (wins, tries) at removing `mode`; embodiment None pools every embodiment."""
        table = self._view()["fixes"]
        out: dict[str, tuple[int, int]] = {}
        for emb, modes in table.items():
            if embodiment is not None and emb != embodiment:
                continue
            for edit, v in modes.get(mode, {}).items():
                w, t = out.get(edit, (0, 0))
                out[edit] = (w + int(v.get("wins", 0)), t + int(v.get("tries", 0)))
        return out

    def incidence(self, scope: str) -> tuple[dict[str, int], int]:
        """(failure mode -> first attempts showing it, first attempts seen) for 'emb' or 'emb/kind'."""
        table = dict(self._view()["incidence"].get(scope, {}))
        n = int(table.pop("_tasks", 0))
        return {k: int(v) for k, v in table.items()}, n

    def primed_record(self, embodiment: str, edit: str) -> tuple[int, int]:
        """(first attempts accepted, first attempts primed) with this edit on this embodiment."""
        v = self._view()["primed"].get(embodiment, {}).get(edit, {})
        return int(v.get("wins", 0)), int(v.get("tries", 0))

    def first_attempt_record(self, embodiment: str) -> tuple[int, int]:
        """(accepted, tried) first attempts on this embodiment that memory did not prime."""
        v = self._view().get("first_attempts", {}).get(embodiment, {})
        return int(v.get("wins", 0)), int(v.get("tries", 0))

    def outcome(self, scope: str, mode: str, edit: str) -> tuple[int, int]:
        """(times it helped, times tried): refinement `edit` applied to a clip whose leading failure mode
        was `mode`, in scope 'emb/kind' or 'emb'; helped = it raised the bottleneck score."""
        v = self._view().get("outcomes", {}).get(scope, {}).get(mode, {}).get(edit, {})
        return int(v.get("wins", 0)), int(v.get("tries", 0))

    def mode_outcome(self, scope: str, mode: str) -> tuple[int, int]:
        """(times any refinement helped, times any was tried) on clips led by `mode`, in `scope`."""
        table = self._view().get("outcomes", {}).get(scope, {}).get(mode, {})
        wins = sum(int(v.get("wins", 0)) for v in table.values())
        return wins, sum(int(v.get("tries", 0)) for v in table.values())

    def recovery(self, scope: str, state: str) -> tuple[int, int]:
        """(tasks accepted in the end, tasks that were ever in `state`) for scope 'emb[/kind[/method]]';
        states (`priming.task_states`) are where a task stood after a rejected refinement."""
        v = self._view().get("recovery", {}).get(scope, {}).get(state, {})
        return int(v.get("rescued", 0)), int(v.get("tasks", 0))

    def negatives(self, embodiment: str) -> list[str]:
        """Negative-prompt phrases seen in accepted prompts, most used first."""
        table = self._view()["negatives"].get(embodiment, {})
        return [k for k, _ in sorted(table.items(), key=lambda kv: (-kv[1], kv[0]))]

    def calibration(self, scope: str, quantity: str) -> tuple[float, int]:
        """(geometric-mean factor, samples) by which accepted routes differed from first estimates,
        e.g. scope 'g1/straight_line/range:shelf', quantity 'distance': ranges 20 % short give 1.2."""
        factor, n, _ = self.calibration_stats(scope, quantity)
        return factor, n

    def calibration_stats(self, scope: str, quantity: str) -> tuple[float, int, float]:
        """(geometric-mean factor, samples, spread): spread is the standard deviation of log(ratio), so a
        factor pooled from estimates that disagree (some 40 % short, some 40 % long) says so."""
        v = self._view().get("calibration", {}).get(scope, {}).get(quantity, {})
        n = int(v.get("n", 0))
        if not n:
            return 1.0, 0, float("inf")
        mean = float(v.get("sum_log", 0.0)) / n
        if "sum_sq" not in v:  # written before spreads were kept: unknown, so never trusted
            return float(np.exp(mean)), n, float("inf")
        spread = float(np.sqrt(max(0.0, float(v["sum_sq"]) / n - mean * mean)))
        return float(np.exp(mean)), n, spread

    def calibration_agreement(self, scope: str, quantity: str) -> float | None:
        """Share of the scope's samples that needed a correction the way the pooled one goes (a task accepted
        at its estimate needed none). A mean pulled by one outlier while most tasks needed nothing (or the
        other way) is not a systematic bias. None when the counts were not kept (older files)."""
        v = self._view().get("calibration", {}).get(scope, {}).get(quantity, {})
        n = int(v.get("n", 0))
        if not n or "n_up" not in v:
            return None
        up = float(v.get("sum_log", 0.0)) >= 0
        return float(v["n_up"] if up else v["n_down"]) / n

    # -- writing -------------------------------------------------------------------------------
    def record_calibration(self, scope: str, quantity: str, ratio: float) -> None:
        """Add one accepted/estimated ratio (stored as a log sum + count, so shards merge by addition)."""
        if ratio > 0 and np.isfinite(ratio):
            log_r = float(np.log(ratio))
            entry = {"sum_log": log_r, "sum_sq": log_r * log_r, "n": 1,
                     # which way this task needed its estimate corrected, if at all (for the majority check)
                     "n_up": int(log_r > CALIBRATION_SIGN_EPS), "n_down": int(log_r < -CALIBRATION_SIGN_EPS)}
            self._add({"calibration": {scope: {quantity: entry}}})

    def record_task(self, outcome: TaskOutcome) -> None:
        """Record one finished task: the pairing outcome, which edits were tried and which won, the
        failure modes of its first attempt, (edit, mode, removed?) per refinement, priming outcome, and the
        states it went through after a rejected refinement (under every scope in `state_scopes`)."""
        o, emb = outcome, outcome.embodiment
        pairing = {"attempts": 1, "passes": int(o.passed)}
        delta: dict[str, Any] = {"tasks": 1, "pairings": {emb: {o.generator: pairing}}}
        strat: dict[str, Any] = {}
        for edit in o.tried_edits:
            strat.setdefault(edit, {"tries": 0, "wins": 0})["tries"] += 1
        if o.passed:
            for edit in o.accepted_edits:
                strat.setdefault(edit, {"tries": 0, "wins": 0})["wins"] += 1
            phrases = [p.strip() for p in o.negative.split(",") if p.strip()]
            if phrases:
                delta["negatives"] = {emb: {p: 1 for p in phrases}}
        if strat:
            delta["strategies"] = {f"{emb}/{o.kind}/{o.generator}": strat}
        fixes = _tally((mode, edit, removed) for edit, mode, removed in o.fix_outcomes)
        if fixes:
            delta["fixes"] = {emb: fixes}
        seen = {m: 1 for m in o.first_modes}
        delta["incidence"] = {emb: {"_tasks": 1, **seen}, f"{emb}/{o.kind}": {"_tasks": 1, **seen}}
        outcomes = _tally(o.edit_outcomes)
        if outcomes:
            delta["outcomes"] = {f"{emb}/{o.kind}": outcomes, emb: outcomes}
        if o.states:
            cells = {st: {"tasks": 1, "rescued": int(o.passed)} for st in set(o.states)}
            delta["recovery"] = {scope: cells for scope in o.state_scopes}
        if o.primed_edits:
            delta["primed"] = {emb: {e: {"tries": 1, "wins": int(o.first_accepted)} for e in o.primed_edits}}
        else:  # the base rate a priming has to beat
            delta["first_attempts"] = {emb: {"tries": 1, "wins": int(o.first_accepted)}}
        self._add(delta)

    def _add(self, delta: dict[str, Any]) -> None:
        _add_counts(self._delta, delta)
        self._merged = None

    def flush(self) -> None:
        """Merge this process's delta into the file (lock, re-read, add, atomic replace)."""
        if self.path is None or not self._delta:
            return
        with locked(self.path):
            merged = _read_json(self.path)
            _add_counts(merged, self._delta)
            atomic_write_json(self.path, merged)
        self._base, self._delta, self._merged = merged, {}, None

    @staticmethod
    def merge_files(paths: list[Path], out: Path) -> None:
        """Combine long-term memories written by separate machines (sum of counts)."""
        merged = _empty()
        for p in paths:
            data = _read_json(p)
            _add_counts(merged, {k: v for k, v in data.items() if k != "version"})
        atomic_write_json(out, merged)


@dataclass
class ShortTermEntry:
    iteration: int
    refinement: str
    bottleneck: str
    score_before: float
    score_after: float | None = None  # bottleneck score of the clip the refinement produced
    modes: tuple[str, ...] = ()  # failure modes of the base clip that this refinement addresses
    modes_after: tuple[str, ...] | None = None  # failure modes of the clip it produced
    lead_mode: str = ""  # the base clip's leading (worst) failure mode

    def fix_outcomes(self) -> list[tuple[str, str, bool]]:
        """(refinement, mode, removed?) for each addressed mode, once the new clip has been judged."""
        if self.modes_after is None:
            return []
        return [(self.refinement, m, m not in self.modes_after) for m in self.modes]

    @property
    def failed(self) -> bool:
        return self.score_after is not None and self.score_after <= self.score_before


@dataclass
class ShortTermMemory:
    """Per-task history: which refinements were tried for which bottleneck and whether they helped."""

    entries: list[ShortTermEntry] = field(default_factory=list)

    def add(self, entry: ShortTermEntry) -> None:
        self.entries.append(entry)

    def resolve_last(self, scores: dict[str, float], modes: tuple[str, ...] = ()) -> None:
        """Fill in the outcome of the latest refinement once its clip has been scored."""
        if self.entries and self.entries[-1].score_after is None:
            self.entries[-1].score_after = float(scores[self.entries[-1].bottleneck])
            self.entries[-1].modes_after = tuple(modes)

    def tried(self) -> set[str]:
        return {e.refinement for e in self.entries}

    def failed(self) -> set[str]:
        return {e.refinement for e in self.entries if e.failed}

    def fix_outcomes(self) -> tuple[tuple[str, str, bool], ...]:
        return tuple(o for e in self.entries for o in e.fix_outcomes())

    def edit_outcomes(self) -> tuple[tuple[str, str, bool], ...]:
        """(leading failure mode, refinement, helped?) for every judged refinement."""
        return tuple((e.lead_mode, e.refinement, not e.failed) for e in self.entries
                     if e.score_after is not None and e.lead_mode)

    def to_list(self) -> list[dict[str, Any]]:
        return [e.__dict__ | {"failed": e.failed} for e in self.entries]


@dataclass
class MemoryView:
    """What a backend may read: the rules text, long-term memory and this task's short-term memory."""

    rules: str
    long_term: LongTermMemory
    short_term: ShortTermMemory
