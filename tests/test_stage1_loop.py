"""Loop logic with scripted backends: acceptance, K_max, bottleneck targeting, both memories."""

from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import replace

import numpy as np
import pytest

from stage1_agent.loop import ImaginationLoop, LoopConfig
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules
from stage1_agent.orchestrators.rule import RuleOrchestrator
from stage1_agent.records import Critique, Evaluation, Prompt, Scores, Task, TaskOutcome, Video
from stage1_agent.routing import route


class ScriptedGenerator:
    def __init__(self, name: str = "scripted") -> None:
        self.name = name
        self.calls: list[Prompt] = []

    def supports(self, task: Task) -> bool:
        return True

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video:
        self.calls.append(prompt)
        return Video(np.zeros((3, 8, 8, 3), np.uint8), 10, self.name, info={"edits": prompt.edits})


class ScriptedJudge:
    """Scores depend on which edits the prompt carries: each named edit lifts one score."""

    name = "scripted"

    def __init__(self, base: dict[str, float], lifts: dict[str, tuple[str, float]], modes: dict[str, list[str]]) -> None:
        self.base, self.lifts, self.modes = base, lifts, modes

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        s = dict(self.base)
        for edit in prompt.edits:
            if edit in self.lifts:
                key, amount = self.lifts[edit]
                s[key] = min(100.0, s[key] + amount)
        scores = Scores(**s)
        return Evaluation(scores, Critique(self.modes.get(scores.lowest(), [])))


class FixedPrompter:
    name = "fixed"

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt:
        return Prompt("walk forward", generator=generator)


def _task() -> Task:
    return Task("t0", "Walk forward and stop at the door", "g1", image=np.zeros((8, 8, 3), np.uint8), category="straight")


def _loop(judge, ltm=None, k_max=5, generators=None) -> ImaginationLoop:
    gens = generators or {"scripted": ScriptedGenerator()}
    return ImaginationLoop(gens, FixedPrompter(), judge, RuleOrchestrator(), long_term=ltm, rules=load_rules(),
                           config=LoopConfig(k_max=k_max))


def test_accepts_at_tau_on_first_iteration():
    judge = ScriptedJudge({"PA": 80.0, "PP": 80.0, "VQ": 80.0}, {}, {})
    result = _loop(judge).run(_task())
    assert result.passed and result.num_iterations == 1 and result.best_iteration == 1


def test_rejects_just_below_tau_and_stops_at_k_max():
    judge = ScriptedJudge({"PA": 79.0, "PP": 79.0, "VQ": 79.9}, {}, {"PA": ["no_stop"]})
    result = _loop(judge, k_max=5).run(_task())
    assert not result.passed
    assert result.num_iterations == 5 and result.stopped == "k_max: 5 iterations without a pass"
    assert result.best_video is not None  # the best video found is still returned


def test_never_exceeds_k_max_with_endless_options():
    judge = ScriptedJudge({"PA": 10.0, "PP": 10.0, "VQ": 10.0}, {"clearance_up": ("PP", 1.0)}, {"PP": ["collision"], "PA": ["no_stop"]})
    result = _loop(judge, k_max=3).run(_task())
    assert result.num_iterations == 3 and not result.passed


def test_refinement_targets_the_lowest_score():
    judge = ScriptedJudge({"PA": 95.0, "PP": 40.0, "VQ": 90.0}, {"clearance_up": ("PP", 50.0)}, {"PP": ["collision"]})
    result = _loop(judge).run(_task())
    first = result.iterations[0]
    assert first.bottleneck == "PP" and first.refinement == "clearance_up"
    assert result.passed and result.num_iterations == 2


def test_short_term_memory_prevents_repeating_a_failed_refinement():
    # clearance_up does nothing here: it must be tried at most once, then the loop moves on.
    judge = ScriptedJudge({"PA": 95.0, "PP": 40.0, "VQ": 90.0}, {"negative_physics": ("PP", 50.0)}, {"PP": ["collision"]})
    result = _loop(judge).run(_task())
    refinements = [r.refinement for r in result.iterations if r.refinement]
    assert refinements.count("clearance_up") == 1
    assert "negative_physics" in refinements and result.passed


def test_failed_edit_is_rolled_back_to_best_prompt():
    judge = ScriptedJudge({"PA": 95.0, "PP": 40.0, "VQ": 90.0}, {"clearance_up": ("PP", -20.0), "negative_physics": ("PP", 50.0)},
                          {"PP": ["collision"]})
    gen = ScriptedGenerator()
    result = _loop(judge, generators={"scripted": gen}).run(_task())
    assert result.passed
    assert "clearance_up" not in gen.calls[-1].edits  # the harmful edit was not kept


def test_long_term_memory_changes_later_first_attempts(tmp_path):
    judge = ScriptedJudge({"PA": 95.0, "PP": 40.0, "VQ": 90.0}, {"clearance_up": ("PP", 50.0)}, {"PP": ["collision"]})
    ltm = LongTermMemory(tmp_path / "ltm.json")
    first = _loop(judge, ltm=ltm).run(_task())
    assert first.num_iterations == 2
    again = _loop(judge, ltm=LongTermMemory(tmp_path / "ltm.json")).run(replace(_task(), task_id="t0b"))
    assert again.num_iterations == 2  # one rescue is not yet evidence enough to prime
    reloaded = LongTermMemory(tmp_path / "ltm.json")  # persisted across runs
    second = _loop(judge, ltm=reloaded).run(replace(_task(), task_id="t1"))
    assert "clearance_up" in second.iterations[0].prompt.edits
    assert second.passed and second.num_iterations == 1
    # Without memory the same task needs the refinement again.
    no_mem = ImaginationLoop({"scripted": ScriptedGenerator()}, FixedPrompter(), judge, RuleOrchestrator(), long_term=reloaded,
                             config=LoopConfig(use_long_term_memory=False)).run(_task())
    assert no_mem.num_iterations == 2


def test_missing_verdict_is_never_a_score():
    class Mute:
        name = "mute"

        def evaluate(self, task, video, prompt):
            return Evaluation(None, Critique(["evaluator_missing"]))

    result = _loop(Mute(), k_max=2).run(_task())
    assert not result.passed and result.best_scores is None
    assert all(r.scores is None for r in result.iterations)


def test_routing_by_embodiment_and_memory(tmp_path):
    gens = {"wan2.2": ScriptedGenerator("wan2.2"), "ltx": ScriptedGenerator("ltx")}
    img = np.zeros((8, 8, 3), np.uint8)
    assert route(Task("a", "go", "g1", image=img), gens, None) == "wan2.2"
    assert route(Task("b", "go", "drone", image=img), gens, None) == "ltx"
    assert route(Task("c", "go", "wheeled", image=img, goal_image=img), gens, None) == "ltx"
    ltm = LongTermMemory(None)
    for _ in range(4):
        ltm.record_task(TaskOutcome(embodiment="g1", kind="straight", generator="ltx", passed=True, accepted_edits=(), tried_edits=(), negative=""))
        ltm.record_task(TaskOutcome(embodiment="g1", kind="straight", generator="wan2.2", passed=False, accepted_edits=(), tried_edits=(), negative=""))
    assert route(Task("d", "go", "g1", image=img), gens, ltm) == "ltx"


def _writer(path: str, n: int) -> None:
    ltm = LongTermMemory(path)
    for _ in range(n):
        ltm.record_task(TaskOutcome(embodiment="g1", kind="obstacle", generator="sim", passed=True, accepted_edits=("clearance_up",),
                        tried_edits=("clearance_up",), negative="flicker"))
        ltm.flush()


def test_long_term_memory_concurrent_shards_lose_nothing(tmp_path):
    path = str(tmp_path / "ltm.json")
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(path, 10)) for _ in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(30)
    data = json.loads((tmp_path / "ltm.json").read_text())
    assert data["tasks"] == 30
    assert data["strategies"]["g1/obstacle/sim"]["clearance_up"]["wins"] == 30
    assert not list(tmp_path.glob("*.tmp"))


def test_long_term_memory_rejects_corrupt_file(tmp_path):
    bad = tmp_path / "ltm.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="is not valid JSON"):
        LongTermMemory(bad)


def test_short_term_memory_marks_failures():
    from stage1_agent.memory import ShortTermEntry

    stm = ShortTermMemory()
    stm.add(ShortTermEntry(1, "slow_down", "PP", 50.0))
    stm.resolve_last({"PA": 1.0, "PP": 45.0, "VQ": 1.0})
    assert stm.failed() == {"slow_down"}


def test_failure_mode_memory_primes_later_first_attempts_of_other_kinds(tmp_path):
    """A fix learned for a failure mode on one task kind is applied up-front on another kind of the same
    embodiment once that mode is common on first attempts; a priming that stops paying off is dropped."""
    from stage1_agent.memory import LongTermMemory
    from stage1_agent.priming import PrimingPolicy, prime_from_memory
    from stage1_agent.records import Prompt, Task

    ltm = LongTermMemory(tmp_path / "ltm.json")
    common = dict(embodiment="g1", generator="sim", negative="", accepted_edits=(), tried_edits=())
    for _ in range(2):  # the fix worked on two earlier tasks: enough evidence to apply it up-front
        ltm.record_task(TaskOutcome(kind="path_following", passed=True, first_modes=("near_collision",),
                        fix_outcomes=(("clearance_up", "near_collision", True), ("reseed", "near_collision", False)), **common))
    for _ in range(2):
        ltm.record_task(TaskOutcome(kind="obstacle_avoidance", passed=True, first_modes=("near_collision",), **common))
    ltm.flush()
    ltm = LongTermMemory(tmp_path / "ltm.json")  # re-read from disk: the file is the memory
    task = Task(task_id="x", instruction="Walk around the box and stop at the door", embodiment="g1", category="obstacle_avoidance")
    primed, keys = prime_from_memory(Prompt("walk"), task, ltm, PrimingPolicy())
    assert keys == ("clearance_up",) and primed.motion.clearance_m is not None
    other = Task(task_id="y", instruction="Walk forward", embodiment="drone", category="obstacle_avoidance")
    assert prime_from_memory(Prompt("fly"), other, ltm, PrimingPolicy())[1] == ()  # no incidence on drones yet

    for _ in range(2):  # primed twice, first attempt rejected both times
        ltm.record_task(TaskOutcome(kind="obstacle_avoidance", passed=True, primed_edits=("clearance_up",), first_accepted=False, **common))
    assert prime_from_memory(Prompt("walk"), task, ltm, PrimingPolicy())[1] == ()


def test_v1_long_term_memory_files_still_load(tmp_path):
    import json

    from stage1_agent.memory import LTM_VERSION, LongTermMemory

    path = tmp_path / "old.json"
    path.write_text(json.dumps({"version": 1, "pairings": {"g1": {"sim": {"attempts": 2, "passes": 1}}}, "strategies": {},
                                "negatives": {}, "tasks": 2}))
    ltm = LongTermMemory(path)
    assert ltm.generator_stats("g1") == {"sim": (1, 2)} and ltm.incidence("g1") == ({}, 0)
    ltm.record_task(TaskOutcome(embodiment="g1", kind="turning", generator="sim", passed=True, accepted_edits=(), tried_edits=(), negative=""))
    ltm.flush()
    assert json.loads(path.read_text())["version"] == LTM_VERSION


class CollidingGenerator(ScriptedGenerator):
    """A rehearsal that hits something until the prompt asks for more clearance."""

    def generate(self, task: Task, prompt: Prompt, *, seed: int) -> Video:
        video = super().generate(task, prompt, seed=seed)
        safe = "clearance_up" in prompt.edits
        video.info.update(collided=not safe, min_clearance=0.3 if safe else 0.0)
        return video


def test_collision_veto_blocks_acceptance_even_when_the_mean_clears_tau():
    # PA = VQ = 100 and PP = 45: mean 81.7 >= tau, yet the rehearsal collided.
    judge = ScriptedJudge({"PA": 100.0, "PP": 45.0, "VQ": 100.0}, {"clearance_up": ("PP", 55.0)}, {"PP": ["collision"]})
    judge.use_sim_facts = True  # an oracle judge: the veto reads the rehearsal's facts with it
    gen = CollidingGenerator()
    result = _loop(judge, generators={"scripted": gen}).run(_task())
    first = result.iterations[0]
    assert first.scores.mean >= 80.0 and not first.accepted
    assert "collision" in first.critique.blocking and first.critique.failure_modes[0] == "collision"
    assert first.refinement == "clearance_up"  # the veto's mode is what the loop then fixes
    assert result.passed and result.best_iteration == 2 and result.iterations[-1].accepted
    # A judge held to pixels (every default) leaves the rehearsal's facts to the report: tau alone decides.
    judge = ScriptedJudge({"PA": 100.0, "PP": 45.0, "VQ": 100.0}, {"clearance_up": ("PP", 55.0)}, {"PP": ["collision"]})
    honest = _loop(judge, generators={"scripted": CollidingGenerator()}).run(_task())
    assert honest.passed and honest.best_iteration == 1 and honest.iterations[0].facts["collided"]


def test_clearance_below_the_margin_blocks_and_a_vetoed_clip_never_outranks_a_safe_one():
    from stage1_agent.veto import CLEARANCE, veto_modes

    assert veto_modes({"collided": False, "min_clearance": 0.002}) == [CLEARANCE]
    assert veto_modes({"collided": False, "min_clearance": 0.2}) == []
    assert veto_modes({}) == []  # no rehearsal facts (photo generators): tau alone decides

    class Grazing(ScriptedGenerator):
        def generate(self, task, prompt, *, seed):
            video = super().generate(task, prompt, seed=seed)
            video.info.update(collided=False, min_clearance=0.0 if not prompt.edits else 0.3)
            return video

    # The grazing first clip scores higher than every safe one, but none passes: the safe one is returned.
    judge = ScriptedJudge({"PA": 100.0, "PP": 60.0, "VQ": 100.0}, {}, {"PP": ["near_collision"]})

    class Lower(ScriptedJudge):
        use_sim_facts = True  # an oracle judge: the veto reads the rehearsal's facts with it

        def evaluate(self, task, video, prompt):
            ev = super().evaluate(task, video, prompt)
            return ev if not prompt.edits else Evaluation(Scores(60.0, 60.0, 60.0), Critique(["near_collision"]))

    result = _loop(Lower(judge.base, {}, judge.modes), k_max=3, generators={"scripted": Grazing()}).run(_task())
    assert not result.passed and result.iterations[0].critique.blocking == [CLEARANCE]
    assert result.best_iteration != 1


def test_long_term_memory_rules_out_edits_that_never_helped():
    from stage1_agent.intent import parse_instruction
    from stage1_agent.orchestrators.candidates import FUTILE_AFTER, allowed

    ltm = LongTermMemory(None)
    for _ in range(FUTILE_AFTER):
        ltm.record_task(TaskOutcome(embodiment="g1", kind="straight", generator="scripted", passed=False, accepted_edits=(),
                        tried_edits=("add_stop",), negative="", edit_outcomes=(("no_stop", "add_stop", False),)))
    task = _task()
    intent = parse_instruction(task.instruction)
    with_memory = MemoryView(load_rules(), ltm, ShortTermMemory())
    assert "add_stop" not in [r.key for r in allowed(task, Prompt("x"), "PA", with_memory, intent, "no_stop")]
    # ... only for clips led by that failure mode, and never without memory.
    assert "add_stop" in [r.key for r in allowed(task, Prompt("x"), "PA", with_memory, intent, "wrong_turn")]
    fresh = MemoryView(load_rules(), LongTermMemory(None), ShortTermMemory())
    assert "add_stop" in [r.key for r in allowed(task, Prompt("x"), "PA", fresh, intent, "no_stop")]


def test_memory_stops_spending_iterations_on_refinements_that_never_help():
    judge = ScriptedJudge({"PA": 40.0, "PP": 90.0, "VQ": 90.0}, {}, {"PA": ["no_stop"]})  # nothing ever helps
    ltm = LongTermMemory(None)
    loop = _loop(judge, ltm=ltm)
    counts = [loop.run(replace(_task(), task_id=f"t{i}")).num_iterations for i in range(5)]
    assert counts[0] == 5 and counts[-1] < counts[0]
    no_memory = ImaginationLoop({"scripted": ScriptedGenerator()}, FixedPrompter(), judge, RuleOrchestrator(), long_term=ltm,
                                rules=load_rules(), config=LoopConfig(use_long_term_memory=False))
    assert no_memory.run(_task()).num_iterations == 5  # the ablation never reads memory


class TurnPrompter:
    name = "turn"

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt:
        from stage1_agent.records import MotionPlan
        return Prompt("turn right", generator=generator,
                      motion=MotionPlan(forward=0.0, turn_deg=-60.0, goal_forward_m=0.0, goal_left_m=0.0))


class ViewpointTurnJudge:
    """A landmark re-located differently from each viewpoint: the clip turned to -80 deg scores below the
    one turned to -60, yet its measurement (-110) is where the landmark really is."""

    name = "viewpoint"
    TABLE = {-60.0: (40.0, -80.0), -80.0: (35.0, -110.0)}

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        turn = prompt.motion.turn_deg
        if abs(turn + 110.0) < 1.0:
            return Evaluation(Scores(100.0, 100.0, 100.0), Critique([]))
        pa, corr = self.TABLE.get(round(turn, 1), (30.0, -60.0))
        return Evaluation(Scores(pa, 90.0, 90.0), Critique(["under_turn"], "", {"turn_correction_deg": corr}))


def test_measured_edit_reapplies_the_latest_clips_measurement_after_a_rollback():
    loop = ImaginationLoop({"scripted": ScriptedGenerator()}, TurnPrompter(), ViewpointTurnJudge(), RuleOrchestrator(),
                           rules=load_rules(), config=LoopConfig(k_max=5, use_long_term_memory=False))
    task = Task("t1", "Stay in place and turn right to look at the nearest pallet.", "g1",
                image=np.zeros((8, 8, 3), np.uint8), category="turning")
    result = loop.run(task)
    turns = [r.prompt.motion.turn_deg for r in result.iterations]
    # -60 measured -80; -80 scored lower (rolled back) but measured -110: the next edit uses that, from the best
    # prompt, instead of oscillating back to -80 or -60.
    assert turns[:2] == [-60.0, -80.0]
    assert result.passed and turns[2] == -110.0 and result.num_iterations == 3
    assert result.iterations[2].prompt.edits[0] == "turn_more"  # refined from the best (-60) prompt's edit log


def test_an_instruction_no_rule_reads_fails_without_a_default_route(tmp_path):
    from stage1_agent.evaluators.metric import MetricEvaluator
    from stage1_agent.loop import NOT_UNDERSTOOD
    from stage1_agent.runner import write_result
    from stage1_agent.config import Stage1Config

    task = replace(_task(), instruction="Geh bis zur T\u00fcr und bleib stehen")
    gen = ScriptedGenerator()
    loop = ImaginationLoop({"scripted": gen}, FixedPrompter(), MetricEvaluator(), RuleOrchestrator(), rules=load_rules())
    result = loop.run(task)
    assert not result.passed and result.num_iterations == 0 and not gen.calls  # nothing was imagined
    assert result.stopped.startswith(NOT_UNDERSTOOD) and "metric" in result.stopped
    report = write_result(tmp_path, task, result, Stage1Config(), 0.0)
    assert report["stopped"].startswith(NOT_UNDERSTOOD) and report["video"] is None
    # A prompter and a judge that read the instruction themselves (VLMs) are not held to the parser.
    judge = ScriptedJudge({"PA": 90.0, "PP": 90.0, "VQ": 90.0}, {}, {})
    assert _loop(judge).run(task).passed


def test_one_model_backed_backend_is_resident_at_a_time():
    """Before each phase, every other backend that holds weights is moved to host memory."""
    calls: list[str] = []

    class Resident:
        def __init__(self, inner, name):
            self.inner, self.name, self.model_id = inner, name, ""

        def __getattr__(self, key):
            return getattr(self.inner, key)

        def to_host(self):
            calls.append(f"host:{self.name}")

    gen = ScriptedGenerator()
    judge = ScriptedJudge({"PA": 79.0, "PP": 79.0, "VQ": 79.0}, {}, {"PA": ["no_stop"]})
    prompter, generator, evaluator = Resident(FixedPrompter(), "vlm"), Resident(gen, "gen"), Resident(judge, "judge")
    generator.generate = lambda *a, **k: calls.append("generate") or gen.generate(*a, **k)
    evaluator.evaluate = lambda *a: calls.append("evaluate") or judge.evaluate(*a)
    loop = ImaginationLoop({"scripted": generator}, prompter, evaluator, RuleOrchestrator(), rules=load_rules(),
                           config=LoopConfig(k_max=2))
    loop.run(_task())
    # The prompter's phase sends the generator and judge away; the generator's the prompter and judge; ...
    assert calls[:2] == ["host:gen", "host:judge"]
    assert calls[2:5] == ["host:vlm", "host:judge", "generate"] and calls[5:8] == ["host:vlm", "host:gen", "evaluate"]
    from stage1_agent.residency import memory_plan

    assert "one model resident at a time" in memory_plan(loop.components)


class UnverifiedJudge:
    """Nothing wrong that it can see, but the target is one the pixels cannot confirm."""

    name = "unverified"

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        return Evaluation(Scores(90.0, 100.0, 100.0), Critique(["target_unverified"], blocking=["target_unverified"]))


def test_an_unverifiable_target_is_never_accepted_and_not_refined():
    gen = ScriptedGenerator()
    result = _loop(UnverifiedJudge(), generators={"scripted": gen}).run(_task())
    assert not result.passed and result.best_video is not None  # the clip is returned, unaccepted
    assert result.num_iterations == 1 and len(gen.calls) == 1  # no refinement can confirm it: the search stops
    assert "cannot be verified" in result.stopped


class TurnGuessPrompter:
    """A turn in place whose target was not in I_0 (the offline grounding's guess from the words)."""

    name = "turn-guess"

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt:
        from stage1_agent.records import MotionPlan

        plan = MotionPlan(forward=0.0, turn_deg=90.0, goal_forward_m=0.0, goal_left_m=0.0, target="red marker",
                          grounding_method="turn_instruction:90")
        return Prompt("turn left", motion=plan, generator=generator)


def test_a_turn_whose_target_i0_hides_is_explored_first(monkeypatch):
    import stage1_agent.loop as loop_mod

    gen = ScriptedGenerator()
    from stage1_agent.records import MotionPlan

    seen = MotionPlan(turn_deg=120.0, goal_forward_m=0.0, goal_left_m=0.0, grounding="red marker seen at +120",
                      grounding_method="turn_explored")
    monkeypatch.setattr(loop_mod, "look_result", lambda task, video, looking: (seen, seen.grounding))
    judge = ScriptedJudge({"PA": 90.0, "PP": 90.0, "VQ": 90.0}, {}, {})
    loop = ImaginationLoop({"scripted": gen}, TurnGuessPrompter(), judge, RuleOrchestrator(), rules=load_rules())
    result = loop.run(Task("t", "Turn left toward the red marker and hold still.", "g1", category="turning"))
    assert gen.calls[0].motion.turn_deg == pytest.approx(175.0) and "explore" in gen.calls[0].edits  # the sweep
    assert result.iterations[0].refinement == "explore" and result.iterations[0].scores is None  # never a candidate
    assert gen.calls[1].motion.turn_deg == pytest.approx(120.0) and gen.calls[1].motion.grounding_method == "turn_explored"
    assert result.passed and result.best_iteration == 2


class CornerGuessPrompter:
    """A route round a corner whose target I_0 does not show (the offline grounding's corner guess)."""

    name = "corner-guess"

    def build_prompt(self, task: Task, generator: str, memory: MemoryView) -> Prompt:
        from stage1_agent.records import MotionPlan

        plan = MotionPlan(turn_deg=-90.0, goal_forward_m=3.0, goal_left_m=-2.5, target="red marker",
                          grounding_method="corner_guess")
        return Prompt("walk ahead and turn right", motion=plan, generator=generator)


def test_a_goal_round_a_corner_is_looked_for_first(monkeypatch):
    """The corner look walks ahead and turns the instructed way; what it found (goal, and where it stood when it
    saw it) becomes the first candidate's plan, still one route from I_0."""
    import stage1_agent.explore as explore_mod
    import stage1_agent.loop as loop_mod
    from stage1_agent.records import MotionPlan

    monkeypatch.setattr(explore_mod, "first_depth", lambda task: np.full((64, 64), 3.0, np.float32))  # a wall 3 m ahead
    found = MotionPlan(goal_forward_m=4.5, goal_left_m=-2.0, distance_m=4.9, via_m=(2.2, 0.0), grounding="seen round it",
                       grounding_method="path_explored")
    monkeypatch.setattr(loop_mod, "look_result", lambda task, video, looking: (found, found.grounding))
    gen = ScriptedGenerator()
    judge = ScriptedJudge({"PA": 90.0, "PP": 90.0, "VQ": 90.0}, {}, {})
    loop = ImaginationLoop({"scripted": gen}, CornerGuessPrompter(), judge, RuleOrchestrator(), rules=load_rules())
    result = loop.run(Task("t", "Walk ahead, turn right, and stop at the red marker.", "g1", category="path_following"))
    look = gen.calls[0].motion
    assert "explore" in gen.calls[0].edits and look.end_heading_deg == pytest.approx(-100.0)
    assert 0.0 < look.goal_forward_m < 3.0 and look.goal_left_m == 0.0  # stops short of the wall I_0's depth shows
    first = gen.calls[1].motion
    assert (first.goal_forward_m, first.goal_left_m, first.via_m) == (4.5, -2.0, (2.2, 0.0))
    assert first.grounding_method == "path_explored" and first.end_heading_deg is None
    assert result.iterations[0].scores is None and result.best_iteration == 2


def test_a_route_with_no_clip_passing_keeps_its_first_plan_unless_a_refinement_scores_much_higher():
    from stage1_agent.loop import REPLACE_FIRST_MARGIN

    # PP is the bottleneck; each edit lifts it a little, never to tau: the first plan's clip is returned...
    judge = ScriptedJudge({"PA": 95.0, "PP": 20.0, "VQ": 95.0}, {"clearance_up": ("PP", 9.0), "negative_physics": ("PP", 9.0)},
                          {"PP": ["collision"]})
    result = _loop(judge, k_max=3).run(_task())
    assert not result.passed and result.best_iteration == 1
    assert max(r.scores.mean for r in result.iterations) < result.iterations[0].scores.mean + REPLACE_FIRST_MARGIN
    # ... but a refinement that the judge scores REPLACE_FIRST_MARGIN higher replaces it.
    judge = ScriptedJudge({"PA": 60.0, "PP": 10.0, "VQ": 95.0}, {"clearance_up": ("PP", 48.0)}, {"PP": ["collision"]})
    result = _loop(judge, k_max=2).run(_task())
    assert not result.passed and result.best_iteration == 2
    # A first clip the judge read as stalled does not keep its place over a later one that did not stall.
    judge = ScriptedJudge({"PA": 60.0, "PP": 50.0, "VQ": 95.0}, {"clearance_up": ("PP", 20.0)},
                          {"PP": ["collision", "route_stalled"], "PA": ["scale_mismatch_short"]})
    result = _loop(judge, k_max=2).run(_task())
    assert [r.critique.failure_modes for r in result.iterations] == [["collision", "route_stalled"], ["scale_mismatch_short"]]
    assert not result.passed and result.best_iteration == 2
    assert result.iterations[1].scores.mean < result.iterations[0].scores.mean + REPLACE_FIRST_MARGIN
    # A turn in place is judged by the flow's yaw, not a read route length: its best clip is returned.
    judge = ScriptedJudge({"PA": 95.0, "PP": 20.0, "VQ": 95.0}, {"clearance_up": ("PP", 9.0)}, {"PP": ["collision"]})
    turn = Task("t1", "Turn left 90 degrees", "g1", image=np.zeros((8, 8, 3), np.uint8), category="turning")
    result = _loop(judge, k_max=2).run(turn)
    assert not result.passed and result.best_iteration == 2
