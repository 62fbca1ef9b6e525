"""Long-term memory lessons: guessed estimates take the typical accepted value, primed edits that do not
fit a task are dropped after one iteration, and only rejected first attempts count as incidence."""

from __future__ import annotations

import numpy as np

from stage1_agent.loop import DROP_MEMORY, ImaginationLoop, LoopConfig
from stage1_agent.memory import LongTermMemory, MemoryView, load_rules
from stage1_agent.orchestrators.rule import RuleOrchestrator
from stage1_agent.priming import PrimingPolicy, calibrate_from_memory, calibration_scope, is_guess
from stage1_agent.records import Critique, Evaluation, MotionPlan, Prompt, Scores, Task, TaskOutcome, Video


def test_guessed_turns_take_the_typical_accepted_turn_but_sightings_need_agreement() -> None:
    assert is_guess("turn_instruction:90") and is_guess("nominal") and not is_guess("range:shelf")
    assert is_guess("corner_guess") and not is_guess("corner_guess:opening")  # that one read I_0's depth
    memory = LongTermMemory(None)
    ratios = (1.0, 1.5, 1.3, 1.6, 1.1)
    for r in ratios:
        memory.record_calibration(calibration_scope("g1", "turning", "turn_instruction:90"), "turn", r)
        # Squared for the sighting: log spread ~0.35, too wide for a measured estimate, fine for a guess.
        memory.record_calibration(calibration_scope("g1", "turning", "turn_seen:marker"), "turn", r * r)
    task = Task("t", "Turn left toward the red marker and hold still.", "g1", category="turning")
    guess = Prompt("x", motion=MotionPlan(forward=0.0, turn_deg=90.0, goal_forward_m=0.0, goal_left_m=0.0,
                                          grounding_method="turn_instruction:90"))
    out = calibrate_from_memory(guess, task, memory, PrimingPolicy())
    want = 90.0 * float(np.exp(np.mean(np.log(ratios))))
    assert abs(out.motion.turn_deg - want) < 0.2
    seen = Prompt("x", motion=MotionPlan(forward=0.0, turn_deg=40.0, goal_forward_m=0.0, goal_left_m=0.0,
                                         grounding_method="turn_seen:marker"))
    assert calibrate_from_memory(seen, task, memory, PrimingPolicy()).motion == seen.motion
    # Asked 180 is a different guess than asked 90: nothing learned for it yet.
    half = Prompt("x", motion=MotionPlan(forward=0.0, turn_deg=180.0, goal_forward_m=0.0, goal_left_m=0.0,
                                         grounding_method="turn_instruction:180"))
    assert calibrate_from_memory(half, task, memory, PrimingPolicy()).motion == half.motion


class _Gen:
    name = "sim"

    def __init__(self) -> None:
        self.calls: list[Prompt] = []

    def supports(self, task: Task) -> bool:
        return True

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video:
        self.calls.append(prompt)
        return Video(np.zeros((3, 8, 8, 3), np.uint8), 10, self.name)


class _Prompter:
    name = "fixed"

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt:
        return Prompt("walk", generator=generator)


class _JudgeHatingClearance:
    """Accepts a clip unless it was made with a widened clearance (which, on this task, blocks the way)."""

    name = "scripted"

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        if "clearance_up" in prompt.edits:
            return Evaluation(Scores(40.0, 90.0, 100.0), Critique(["scale_mismatch_short"]))
        return Evaluation(Scores(100.0, 100.0, 100.0), Critique([]))


def _primed_memory() -> LongTermMemory:
    memory = LongTermMemory(None)
    common = dict(embodiment="g1", generator="sim", negative="", accepted_edits=(), tried_edits=(), passed=True)
    for _ in range(2):
        memory.record_task(TaskOutcome(kind="obstacle_avoidance", first_modes=("near_collision",),
                           fix_outcomes=(("clearance_up", "near_collision", True),), **common))
    memory.record_task(TaskOutcome(kind="obstacle_avoidance", first_modes=("near_collision",), **common))
    return memory


def test_a_rejected_primed_first_attempt_is_followed_by_the_unprimed_one() -> None:
    gen = _Gen()
    memory = _primed_memory()
    loop = ImaginationLoop({"sim": gen}, _Prompter(), _JudgeHatingClearance(), RuleOrchestrator(), long_term=memory,
                           rules=load_rules(), config=LoopConfig())
    task = Task("t", "Walk around the pallet and stop on the other side.", "g1", category="obstacle_avoidance")
    result = loop.run(task)
    assert "clearance_up" in gen.calls[0].edits  # memory's lesson was tried first
    assert result.iterations[0].refinement == DROP_MEMORY
    assert gen.calls[1].edits == () and result.passed and result.num_iterations == 2
    # Without memory the same task is the plain first attempt, accepted at once.
    plain = ImaginationLoop({"sim": _Gen()}, _Prompter(), _JudgeHatingClearance(), RuleOrchestrator(),
                            rules=load_rules(), config=LoopConfig(use_long_term_memory=False)).run(task)
    assert plain.passed and plain.num_iterations == 1


def test_only_rejected_first_attempts_count_as_incidence() -> None:
    memory = LongTermMemory(None)

    class _SoftModeJudge:
        name = "scripted"

        def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
            return Evaluation(Scores(100.0, 75.0, 100.0), Critique(["near_collision"]))  # soft: still accepted

    loop = ImaginationLoop({"sim": _Gen()}, _Prompter(), _SoftModeJudge(), RuleOrchestrator(), long_term=memory,
                           rules=load_rules(), config=LoopConfig())
    task = Task("t", "Walk to the red marker.", "g1", category="straight_line")
    for _ in range(3):
        assert loop.run(task).passed
    counts, n = memory.incidence("g1")
    assert n == 3 and counts == {}


def test_a_failure_mode_nothing_ever_helped_stops_edits_already_tried_on_it_but_not_new_ones() -> None:
    from stage1_agent.intent import parse_instruction
    from stage1_agent.memory import ShortTermMemory
    from stage1_agent.orchestrators.candidates import HOPELESS_AFTER, futile

    memory = LongTermMemory(None)
    common = dict(embodiment="g1", kind="path_following", generator="sim", negative="", accepted_edits=(),
                  tried_edits=(), passed=False)
    edits = ("reseed", "add_stop", "turn_more")
    for k in range(HOPELESS_AFTER):
        memory.record_task(TaskOutcome(edit_outcomes=(("target_not_seen", edits[k % len(edits)], False),), **common))
    view = MemoryView(load_rules(), memory, ShortTermMemory())
    task = Task("t", "Go ahead, turn left, and stop at the red marker.", "g1", category="path_following")
    intent = parse_instruction(task.instruction)
    assert futile(view, task, intent, "target_not_seen", "reseed")
    assert not futile(view, task, intent, "target_not_seen", "longer_path")  # never tried on it: still allowed
    assert not futile(view, task, intent, "scale_mismatch_short", "reseed")  # another mode: no evidence
    # One edit that helped once makes the mode fixable: only the per-edit rule applies again.
    memory.record_task(TaskOutcome(edit_outcomes=(("target_not_seen", "longer_path", True),), **common))
    assert not futile(view, task, intent, "target_not_seen", "reseed")


def test_one_rescue_is_not_enough_evidence_to_prime() -> None:
    from stage1_agent.priming import prime_from_memory

    memory = LongTermMemory(None)
    common = dict(embodiment="g1", generator="sim", negative="", accepted_edits=(), tried_edits=(), passed=True)
    memory.record_task(TaskOutcome(kind="obstacle_avoidance", first_modes=("collision",), fix_outcomes=(("clearance_up", "collision", True),), **common))
    for _ in range(2):
        memory.record_task(TaskOutcome(kind="obstacle_avoidance", first_modes=("collision",), **common))
    task = Task("t", "Walk around the pallet and stop on the other side.", "g1", category="obstacle_avoidance")
    assert prime_from_memory(Prompt("walk", generator="sim"), task, memory, PrimingPolicy())[1] == ()
    memory.record_task(TaskOutcome(kind="obstacle_avoidance", first_modes=("collision",), fix_outcomes=(("clearance_up", "collision", True),), **common))
    assert prime_from_memory(Prompt("walk", generator="sim"), task, memory, PrimingPolicy())[1] == ("clearance_up",)


def test_a_state_earlier_tasks_were_not_rescued_from_ends_the_loop_early_and_rescues_reopen_it() -> None:
    from stage1_agent.priming import dead_end, state_scopes

    class Stuck:  # every clip is led by the same failure mode and nothing lifts it far enough
        name = "stuck"

        def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
            return Evaluation(Scores(40.0 + 0.5 * len(prompt.edits), 90.0, 90.0), Critique(["wrong_turn"]))

    memory = LongTermMemory(None)
    loop = ImaginationLoop({"sim": _Gen()}, _Prompter(), Stuck(), RuleOrchestrator(), long_term=memory,
                           rules=load_rules(), config=LoopConfig())
    instruction = "Go ahead, turn left, and stop at the red marker."
    policy = PrimingPolicy()
    need = 9  # 0 rescues in 9 tasks: an estimated chance of 1 / 11, below 1 in 10
    results = [loop.run(Task(f"t{i}", instruction, "g1", category="path_following")) for i in range(need + 1)]
    assert all(not r.passed for r in results)
    assert [r.stopped.startswith("memory") for r in results] == [False] * need + [True]
    assert results[-1].num_iterations == 2 < results[0].num_iterations  # stopped after the first rejected refinement
    scopes = state_scopes("g1", "path_following", "")
    assert memory.recovery(scopes[0], "mode:wrong_turn") == (0, need + 1)
    assert memory.recovery(scopes[0], "after:2") == (0, need + 1)
    # Tasks accepted in the end after being in those states make them worth pursuing again ...
    rescued = dict(embodiment="g1", kind="path_following", generator="sim", passed=True, accepted_edits=(), tried_edits=(),
                   negative="", states=("after:2", "mode:wrong_turn"), state_scopes=scopes)
    memory.record_task(TaskOutcome(**rescued))
    assert dead_end(memory, "g1", "path_following", "", "mode:wrong_turn", policy) is None
    assert dead_end(memory, "g1", "path_following", "", "after:2", policy) is None
    # ... unless they are too rare a share of those that were in them.
    for _ in range(10):
        memory.record_task(TaskOutcome(**(rescued | {"passed": False})))
    assert dead_end(memory, "g1", "path_following", "", "after:2", policy)
    assert dead_end(memory, "g1", "path_following", "", "mode:target_not_seen", policy) is None  # no evidence
    # Without long-term memory (the ablation) the loop never stops on memory's word.
    plain = ImaginationLoop({"sim": _Gen()}, _Prompter(), Stuck(), RuleOrchestrator(), long_term=memory, rules=load_rules(),
                            config=LoopConfig(use_long_term_memory=False))
    assert not plain.run(Task("p", instruction, "g1", category="path_following")).stopped.startswith("memory")


def test_experiment_warm_up_tasks_are_in_no_split_of_the_suite() -> None:
    from actionnav.envs.tasks import SPLITS, make_task_suite

    from stage1_agent.experiment import warmup_tasks

    warm = warmup_tasks(["g1"], 20)
    assert len(warm) == 20 and len({t.task_id for t in warm}) == 20
    suite = {t.scene_seed for split in SPLITS for t in make_task_suite("g1", split)}
    assert not suite & {t.sim_task.scene_seed for t in warm}
    assert {t.category for t in warm} == {t.category for t in make_task_suite("g1", "val")}


def test_a_priming_must_beat_unprimed_first_attempts_and_never_credits_itself_as_a_strategy() -> None:
    from stage1_agent.priming import prime_from_memory

    task = Task("t", "Walk around the pallet and stop on the other side.", "g1", category="obstacle_avoidance")
    memory = _primed_memory()
    _, primed = prime_from_memory(Prompt("walk"), task, memory, PrimingPolicy())
    assert primed == ("clearance_up",)
    common = dict(embodiment="g1", kind="obstacle_avoidance", generator="sim", negative="", accepted_edits=(), tried_edits=(),
                  passed=True)
    for _ in range(10):  # unprimed first attempts: 10 of 13 accepted (the helper's 3 were not)
        memory.record_task(TaskOutcome(first_accepted=True, **common))
    assert memory.first_attempt_record("g1") == (10, 13)
    for accepted in (True, True, True, False, False):  # primed ones: 3 of 5, above one half, below 10 / 13
        memory.record_task(TaskOutcome(primed_edits=("clearance_up",), first_accepted=accepted, **common))
    assert prime_from_memory(Prompt("walk"), task, memory, PrimingPolicy())[1] == ()
    # A primed edit kept by the accepted first attempt is not counted as a recovery strategy of the task.
    fresh = _primed_memory()
    loop = ImaginationLoop({"sim": _Gen()}, _Prompter(), _AcceptAll(), RuleOrchestrator(), long_term=fresh,
                           rules=load_rules(), config=LoopConfig())
    result = loop.run(task)
    assert result.passed and result.iterations[0].prompt.edits == ("clearance_up",)
    assert all(key != "clearance_up" for key, _, _ in fresh.strategies("g1", "obstacle_avoidance", "sim"))
    assert fresh.primed_record("g1", "clearance_up") == (1, 1)


class _AcceptAll:
    name = "scripted"

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        return Evaluation(Scores(100.0, 100.0, 100.0), Critique([]))


def test_memory_and_report_files_get_the_normal_permissions(tmp_path) -> None:
    """Atomic JSON writes give what open() would (0644 under umask 022), not the temp file's 0600."""
    import os

    from actionnav.files import atomic_write_json

    old = os.umask(0o022)
    try:
        atomic_write_json(tmp_path / "m.json", {"a": 1})
    finally:
        os.umask(old)
    assert (tmp_path / "m.json").stat().st_mode & 0o777 == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]


def test_a_memory_file_with_a_bad_schema_is_refused_naming_the_entry(tmp_path) -> None:
    import json

    import pytest

    path = tmp_path / "ltm.json"
    good = {"version": 2, "tasks": 3, "pairings": {"g1": {"sim": {"attempts": 3, "passes": 2}}},
            "calibration": {"g1/straight": {"distance": {"sum_log": -0.4, "sum_sq": 0.2, "n": 2}}}}
    path.write_text(json.dumps(good))
    assert LongTermMemory(path).snapshot()["tasks"] == 3  # a signed log sum is fine
    for bad, message in (({"pairings": {"g1": {"sim": {"attempts": -1}}}}, "pairings.g1.sim.attempts is a negative count"),
                         ({"tasks": "3"}, "'tasks' must be a non-negative integer"),
                         ({"strategies": []}, "section 'strategies' must be an object"),
                         ({"lessons": {}}, "unknown section 'lessons'"),
                         ({"fixes": {"g1": {"m": {"e": float("nan")}}}}, "fixes.g1.m.e is nan")):
        path.write_text(json.dumps({**good, **bad}))
        with pytest.raises(ValueError, match=message):
            LongTermMemory(path)


# A version-2 file as the code before `TaskOutcome` wrote it (two turning tasks and one calibration).
V2_FILE = {
    "version": 2, "tasks": 2,
    "calibration": {"g1/turning/turn_instruction": {"turn": {"n": 1, "n_down": 0, "n_up": 1,
                                                              "sum_log": 0.4054651081081644,
                                                              "sum_sq": 0.16440195389316542}}},
    "first_attempts": {"g1": {"tries": 1, "wins": 0}},
    "fixes": {"g1": {"wrong_turn": {"turn_more": {"tries": 1, "wins": 1}}}},
    "incidence": {"g1": {"_tasks": 2, "wrong_turn": 1}, "g1/turning": {"_tasks": 2, "wrong_turn": 1}},
    "negatives": {"g1": {"blur": 1, "flicker": 1}},
    "outcomes": {"g1": {"wrong_turn": {"turn_more": {"tries": 1, "wins": 1}}},
                 "g1/turning": {"wrong_turn": {"turn_more": {"tries": 1, "wins": 1}}}},
    "pairings": {"g1": {"sim": {"attempts": 2, "passes": 1}}},
    "primed": {"g1": {"turn_more": {"tries": 1, "wins": 0}}},
    "recovery": {"g1": {"after:2": {"rescued": 1, "tasks": 1}},
                 "g1/turning": {"after:2": {"rescued": 1, "tasks": 1}}},
    "strategies": {"g1/turning/sim": {"turn_more": {"tries": 1, "wins": 1}}},
}


def test_task_outcomes_write_what_the_keyword_api_wrote_and_such_files_load(tmp_path) -> None:
    import json

    path = tmp_path / "ltm.json"
    memory = LongTermMemory(path)
    turning = dict(embodiment="g1", kind="turning", generator="sim")
    memory.record_task(TaskOutcome(**turning, passed=True, accepted_edits=("turn_more",),
                                   tried_edits=("turn_more",), negative="blur, flicker", first_modes=("wrong_turn",),
                                   fix_outcomes=(("turn_more", "wrong_turn", True),),
                                   edit_outcomes=(("wrong_turn", "turn_more", True),), states=("after:2",),
                                   state_scopes=("g1", "g1/turning")))
    memory.record_task(TaskOutcome(**turning, passed=False, accepted_edits=(), tried_edits=(), negative="",
                                   primed_edits=("turn_more",)))
    memory.record_calibration("g1/turning/turn_instruction", "turn", 1.5)
    assert memory.generator_stats("g1") == {"sim": (1, 2)}  # reads see the unflushed delta
    memory.flush()
    assert json.loads(path.read_text()) == V2_FILE
    path.write_text(json.dumps(V2_FILE))
    again = LongTermMemory(path)
    assert again.snapshot() == V2_FILE and again.recovery("g1/turning", "after:2") == (1, 1)
    again.snapshot()["pairings"]["g1"]["sim"]["passes"] = 99  # a snapshot is the caller's copy
    assert again.generator_stats("g1") == {"sim": (1, 2)}


def test_a_memory_file_of_a_newer_format_is_refused_saying_so(tmp_path) -> None:
    import json

    import pytest

    from stage1_agent.memory import LTM_VERSION

    path = tmp_path / "ltm.json"
    path.write_text(json.dumps({**V2_FILE, "version": LTM_VERSION + 1}))
    with pytest.raises(ValueError, match=f"format version {LTM_VERSION + 1}, newer than this code reads"):
        LongTermMemory(path)
    path.write_text(json.dumps({**V2_FILE, "version": "2"}))
    with pytest.raises(ValueError, match="is not a memory file"):
        LongTermMemory(path)
