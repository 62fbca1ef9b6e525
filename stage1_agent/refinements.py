"""The catalogue of discrete prompt/pipeline edits the loop searches over (paper: motion descriptors,
camera dynamics, negative prompts, generator switch).

Each edit is a pure function of (prompt, intent) with a stable key, so short-term memory can say
"this already failed" and long-term memory can count how often it rescued a task. An edit says itself
which failure modes it targets (names from the failure-mode table) and when it would change anything.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from stage1_agent.failure_modes import BY_NAME
from stage1_agent.targets import route_side
from stage1_agent.intent import Intent
from stage1_agent.records import SCORE_KEYS, Prompt, Task

SWITCH_PREFIX = "switch:"


def _with_descriptor(prompt: Prompt, text: str) -> tuple[str, ...]:
    return prompt.descriptors if text in prompt.descriptors else (*prompt.descriptors, text)


def _with_negative(prompt: Prompt, phrases: str) -> str:
    have = [p.strip() for p in prompt.negative.split(",") if p.strip()]
    for phrase in (p.strip() for p in phrases.split(",")):
        if phrase and phrase not in have:
            have.append(phrase)
    return ", ".join(have)


def _turn_words(deg: float) -> str:
    side = "left" if deg > 0 else "right"
    return f"the camera yaws {side} by about {abs(deg):.0f} degrees"


def _fix_turn(p: Prompt, it: Intent) -> Prompt:
    deg = it.turn_sign * (it.turn_deg or 90.0)
    if p.motion.goal_left_m and it.turn_sign and np.sign(p.motion.goal_left_m) != it.turn_sign:
        p = replace(p, motion=p.motion.with_(goal_left_m=-p.motion.goal_left_m))  # mirror the goal to the asked side
    m = p.motion.with_(turn_deg=deg, turn_phase=it.turn_phase)
    return replace(p, motion=m, descriptors=_with_descriptor(p, _turn_words(deg)))


def rotate_goal(p: Prompt, factor: float, sign: float) -> Prompt:
    """On a route that moves, a bigger / smaller turn means a goal bearing further / less to the side."""
    m = p.motion
    if m.goal_forward_m is None or m.goal_left_m is None or not (m.goal_forward_m or m.goal_left_m):
        return p
    r = float(np.hypot(m.goal_forward_m, m.goal_left_m))
    bearing = float(np.arctan2(m.goal_left_m, m.goal_forward_m))
    if abs(bearing) < np.radians(5.0):
        bearing = sign * np.radians(25.0) * factor
    bearing = float(np.clip(bearing * factor, -np.radians(150.0), np.radians(150.0)))
    return replace(p, motion=m.with_(goal_forward_m=round(r * np.cos(bearing), 3), goal_left_m=round(r * np.sin(bearing), 3)))


def _scale_turn(factor: float) -> Callable[[Prompt, Intent], Prompt]:
    def apply(p: Prompt, it: Intent) -> Prompt:
        deg = p.motion.turn_deg * factor
        p = rotate_goal(p, factor, float(np.sign(deg) or it.turn_sign or 1))
        return replace(p, motion=p.motion.with_(turn_deg=deg), descriptors=_with_descriptor(p, _turn_words(deg)))
    return apply


def _fix_translation(p: Prompt, it: Intent) -> Prompt:
    m = p.motion.with_(forward=float(it.forward), lateral=float(it.lateral))
    word = {1: "moves steadily forward", -1: "moves backward", 0: "stays in place"}[it.forward]
    return replace(p, motion=m, descriptors=_with_descriptor(p, f"the camera {word}"))


def _add_stop(p: Prompt, it: Intent) -> Prompt:
    sd = (p.motion.stop_distance_m or 0.5) + 0.3
    m = p.motion.with_(stop=True, stop_distance_m=sd)
    return replace(p, motion=m, descriptors=_with_descriptor(p, "it decelerates and comes to a complete stop"))


def scale_goal(p: Prompt, factor: float) -> Prompt:
    """Scale the route's length: the grounded goal offset (when known) and the nominal distance."""
    m = p.motion
    changes: dict = {"distance_m": round(m.distance_m * factor, 3)}
    if m.goal_forward_m is not None and m.goal_left_m is not None:
        changes.update(goal_forward_m=round(m.goal_forward_m * factor, 3), goal_left_m=round(m.goal_left_m * factor, 3))
    return replace(p, motion=m.with_(**changes))


def _scale_distance(factor: float) -> Callable[[Prompt, Intent], Prompt]:
    def apply(p: Prompt, it: Intent) -> Prompt:
        return scale_goal(p, factor)
    return apply


def _measured_goal(p: Prompt, measurements: dict) -> Prompt | None:
    """Move the goal to where the judge re-located the landmark in the clip (start frame)."""
    goal = measurements.get("goal_correction")
    if not goal or p.motion.goal_forward_m is None:
        return None
    fwd, left = float(goal[0]), float(goal[1])
    return replace(p, motion=p.motion.with_(goal_forward_m=round(fwd, 3), goal_left_m=round(left, 3),
                                            distance_m=round(float(np.hypot(fwd, left)), 3)))


def _measured_turn(p: Prompt, measurements: dict) -> Prompt | None:
    """Turn by the angle at which the judge saw the landmark (last frame, or the best look in the clip)."""
    deg = measurements.get("turn_correction_deg")
    m = p.motion
    if deg is None or m.goal_forward_m is None or m.goal_forward_m or m.goal_left_m:
        return None
    deg = float(deg)
    return replace(p, motion=p.motion.with_(turn_deg=round(deg, 1)), descriptors=_with_descriptor(p, _turn_words(deg)))


STALL_SHIFT_M = 0.6  # sideways step of the goal when the route to it stalled


def _measured_block(p: Prompt, measurements: dict) -> Prompt | None:
    """Add the point where the judge saw the clip stopped (`blocked_at`, read from its pixels) to the plan's
    blocked points: the planner takes it for an obstacle, so the next route goes round it another way."""
    point = measurements.get("blocked_at")
    if not point or p.motion.goal_forward_m is None:
        return None
    blocked = (*p.motion.blocked_m, (round(float(point[0]), 3), round(float(point[1]), 3)))
    return replace(p, motion=p.motion.with_(blocked_m=blocked),
                   descriptors=_with_descriptor(p, "it takes another way round what blocked the last route"))


def _unmeasured_block(p: Prompt, it: Intent) -> Prompt:
    return p  # without the judge's stall point there is nothing to block; the loop's other edits remain


def _shift_goal(side: float) -> Callable[[Prompt, Intent], Prompt]:
    """Move the planned goal sideways (perpendicular to the way there): a goal the route cannot reach
    (blocked, or hard against an obstacle) is approached from a freer line. After a shift to the other
    side it steps twice as far, so it lands on this side of the original goal, not back on it."""
    def apply(p: Prompt, it: Intent) -> Prompt:
        m = p.motion
        opposite = "shift_goal_right" if side > 0 else "shift_goal_left"
        step = STALL_SHIFT_M * (2.0 if opposite in p.edits else 1.0)
        if m.goal_forward_m is None or m.goal_left_m is None:
            return p
        r = float(np.hypot(m.goal_forward_m, m.goal_left_m))
        if r < 1e-6:
            return p
        nx, ny = -m.goal_left_m / r, m.goal_forward_m / r  # unit normal, + = left of the way
        return replace(p, motion=m.with_(goal_forward_m=round(m.goal_forward_m + side * step * nx, 3),
                                         goal_left_m=round(m.goal_left_m + side * step * ny, 3)))
    return apply


def _keep_side(p: Prompt, it: Intent) -> Prompt:
    """Close the side the words rule out: the obstacle is taken to stand half way to the goal (when the
    grounding did not place it), and the planner keeps off its other side (`generators.sim.side_fence`)."""
    m = p.motion
    middle = m.passing_m or (round(0.5 * float(m.goal_forward_m), 3), round(0.5 * float(m.goal_left_m), 3))
    return replace(p, motion=m.with_(pass_side=it.pass_side, passing_m=middle),
                   descriptors=_with_descriptor(p, f"it passes the obstacle on its {'left' if it.pass_side > 0 else 'right'}"))


def _side_unkept(p: Prompt, task: Task, it: Intent) -> bool:
    return bool(it.pass_side) and _has_goal(p, task, it) and (p.motion.pass_side != it.pass_side or p.motion.passing_m is None)


def _emphasise_motion(p: Prompt, it: Intent) -> Prompt:
    return replace(p, descriptors=_with_descriptor(p, "true camera translation through the space with strong parallax"),
                   negative=_with_negative(p, "static camera, zoom only"))


def _clearance_up(p: Prompt, it: Intent) -> Prompt:
    c = (p.motion.clearance_m if p.motion.clearance_m is not None else 0.4) + 0.25
    return replace(p, motion=p.motion.with_(clearance_m=round(c, 3)),
                   descriptors=_with_descriptor(p, "it keeps a wide berth around every obstacle"),
                   negative=_with_negative(p, "passing through objects, clipping into obstacles"))


def _stop_earlier(p: Prompt, it: Intent) -> Prompt:
    # From the planner's default (stop at the goal) a first step of 0.35 m: a stop that keeps off the wall
    # behind the goal without ending short of the landmark; repeatable for more.
    sd = (p.motion.stop_distance_m if p.motion.stop_distance_m is not None else 0.0) + 0.35
    return replace(p, motion=p.motion.with_(stop_distance_m=round(sd, 3), stop=True),
                   descriptors=_with_descriptor(p, "it stops well before reaching the obstacle ahead"))


def _slow_down(p: Prompt, it: Intent) -> Prompt:
    return replace(p, motion=p.motion.with_(speed_scale=round(p.motion.speed_scale * 0.75, 4)),
                   descriptors=_with_descriptor(p, "slow, careful walking pace"))


def _spread_turn(p: Prompt, it: Intent) -> Prompt:
    return replace(p, motion=p.motion.with_(turn_phase="throughout"),
                   descriptors=_with_descriptor(p, "the turn is gradual and smooth"))


def _no_lateral(p: Prompt, it: Intent) -> Prompt:
    return replace(p, motion=p.motion.with_(lateral=0.0), negative=_with_negative(p, "sideways sliding"))


def _negative_physics(p: Prompt, it: Intent) -> Prompt:
    return replace(p, negative=_with_negative(p, "passing through walls, floating, teleporting, impossible motion"))


def _camera_steady(p: Prompt, it: Intent) -> Prompt:
    return replace(p, motion=p.motion.with_(camera="steady"),
                   descriptors=_with_descriptor(p, "smooth stabilised first-person camera"))


def _negative_artifacts(p: Prompt, it: Intent) -> Prompt:
    return replace(p, negative=_with_negative(p, "flicker, motion blur, warping, distortion, low quality"))


def _reseed(p: Prompt, it: Intent) -> Prompt:
    return replace(p, motion=p.motion.with_(seed=p.motion.seed + 1))


def _always(p: Prompt, task: Task, it: Intent) -> bool:
    return True


def _turns(p: Prompt, task: Task, it: Intent) -> bool:
    return p.motion.turn_deg != 0.0


def _turns_abruptly(p: Prompt, task: Task, it: Intent) -> bool:
    return p.motion.turn_deg != 0.0 and p.motion.turn_phase != "throughout"


def _turn_is_wrong(p: Prompt, task: Task, it: Intent) -> bool:
    """A turn asked but missing or to the other side (or a goal on the other side of the route), or a
    turn planned where none is asked."""
    m = p.motion
    if it.turn_sign == 0:
        return m.turn_deg != 0.0
    side = route_side(task.instruction)
    wrong_side_goal = bool(side and m.goal_left_m and (m.goal_left_m > 0) != (side > 0))
    return m.turn_deg == 0.0 or (m.turn_deg > 0) != (it.turn_sign > 0) or wrong_side_goal


def _translation_is_wrong(p: Prompt, task: Task, it: Intent) -> bool:
    return (p.motion.forward, p.motion.lateral) != (float(it.forward), float(it.lateral))


def _has_goal(p: Prompt, task: Task, it: Intent) -> bool:
    m = p.motion
    known = m.goal_forward_m is not None and m.goal_left_m is not None
    return known and bool(m.goal_forward_m or m.goal_left_m)


def _has_route(p: Prompt, task: Task, it: Intent) -> bool:
    """A turn in place has no route length to scale."""
    m = p.motion
    return bool(m.goal_forward_m or m.goal_left_m) if m.goal_forward_m is not None else m.distance_m > 0


def _stop_asked(p: Prompt, task: Task, it: Intent) -> bool:
    return it.stop


def _wheeled_sideways(p: Prompt, task: Task, it: Intent) -> bool:
    return task.embodiment == "wheeled" and p.motion.lateral != 0.0


@dataclass(frozen=True)
class Refinement:
    key: str
    targets: tuple[str, ...]  # scores it is meant to raise
    modes: tuple[str, ...]  # failure modes it addresses (names from the failure-mode table)
    apply: Callable[[Prompt, Intent], Prompt]
    repeatable: bool = False  # may be applied again after it helped once
    primable: bool = True  # may be applied up-front from long-term memory
    # The same edit sized by the judge's measurement (e.g. the re-located goal) when one is available.
    measured: Callable[[Prompt, dict], Prompt | None] | None = None
    # Whether the edit would change anything for this prompt, task and instruction.
    applicable: Callable[[Prompt, Task, Intent], bool] = _always

    def __post_init__(self) -> None:
        unknown = [m for m in self.modes if m not in BY_NAME]
        unknown += [t for t in self.targets if t not in SCORE_KEYS]
        if unknown:
            raise ValueError(f"refinement {self.key!r} targets unknown failure modes or scores: {unknown}")


CATALOGUE: tuple[Refinement, ...] = (
    Refinement("fix_turn_direction", ("PA",), ("wrong_turn", "missing_turn", "unwanted_turn"), _fix_turn,
               applicable=_turn_is_wrong),
    Refinement("fix_translation", ("PA",), ("wrong_direction", "missing_translation", "unwanted_translation"),
               _fix_translation, applicable=_translation_is_wrong),
    # Route-size edits correct one task's geometry (sized by the judge's measurement); what is systematic
    # about them is learned as a calibration (priming.py), so they are never primed as such.
    Refinement("turn_more", ("PA",), ("under_turn",), _scale_turn(1.3), repeatable=True, primable=False,
               measured=_measured_turn, applicable=_turns),
    Refinement("turn_less", ("PA",), ("over_turn",), _scale_turn(0.75), repeatable=True, primable=False,
               measured=_measured_turn, applicable=_turns),
    Refinement("add_stop", ("PA",), ("no_stop",), _add_stop, applicable=_stop_asked),
    Refinement("longer_path", ("PA",), ("scale_mismatch_short", "target_not_seen"), _scale_distance(1.35),
               repeatable=True, primable=False, measured=_measured_goal, applicable=_has_route),
    Refinement("shorter_path", ("PA",), ("scale_mismatch_long", "overshoot"), _scale_distance(0.75),
               repeatable=True, primable=False, measured=_measured_goal, applicable=_has_route),
    # A stalled route first goes round what stopped it (the judge's stall point joins the map); moving the
    # goal sideways only helps where the goal itself was set against the obstacle.
    Refinement("route_around", ("PA",), ("route_stalled",), _unmeasured_block, repeatable=True, primable=False,
               measured=_measured_block, applicable=_has_goal),
    # ... or, where the route did go the right way round and scraped it (a tracked route cuts its corners),
    # keeps wider of everything.
    Refinement("wide_berth", ("PA",), ("route_stalled",), _clearance_up, primable=False, applicable=_has_goal),
    Refinement("shift_goal_left", ("PA",), ("route_stalled",), _shift_goal(1.0), primable=False,
               applicable=_has_goal),
    Refinement("shift_goal_right", ("PA",), ("route_stalled",), _shift_goal(-1.0), primable=False,
               applicable=_has_goal),
    Refinement("keep_side", ("PA",), ("wrong_side",), _keep_side, applicable=_side_unkept),
    Refinement("emphasise_motion", ("PA", "PP"), ("static_video", "zoom_no_parallax"), _emphasise_motion),
    Refinement("clearance_up", ("PP",), ("collision", "near_collision", "obstacle_fixation"), _clearance_up,
               repeatable=True),
    # Also for a collision: a route that runs into the wall its goal is set against stops short of it.
    Refinement("stop_earlier", ("PP", "PA"),
               ("looming_without_stopping", "obstacle_fixation", "overshoot", "collision"), _stop_earlier,
               repeatable=True),
    Refinement("slow_down", ("PP", "VQ"), ("kinematic_limit", "motion_blur", "looming_without_stopping"),
               _slow_down, repeatable=True),
    Refinement("spread_turn", ("PP",), ("kinematic_limit",), _spread_turn, applicable=_turns_abruptly),
    Refinement("no_lateral", ("PP",), ("nonholonomic_violation",), _no_lateral, applicable=_wheeled_sideways),
    Refinement("negative_physics", ("PP",), ("collision", "implausible_motion"), _negative_physics),
    Refinement("camera_steady", ("VQ",), ("flicker", "jitter", "temporal_incoherence"), _camera_steady),
    Refinement("negative_artifacts", ("VQ",), ("flicker", "motion_blur", "artifacts", "low_sharpness"),
               _negative_artifacts),
    Refinement("reseed", ("VQ", "PA", "PP"), ("artifacts", "temporal_incoherence"), _reseed, repeatable=True,
               primable=False),
)
BY_KEY = {r.key: r for r in CATALOGUE}
# Mirror-image edits: which side works is this scene's geometry, not a lesson for other tasks, so memory
# ranks them as one strategy and catalogue order picks the side.
MIRRORED = {"shift_goal_left": "shift_goal", "shift_goal_right": "shift_goal"}


def strategy_group(key: str) -> str:
    return MIRRORED.get(key, key)


def same_strategy(key: str) -> tuple[str, ...]:
    """`key` and its mirror image, if it has one."""
    return tuple(k for k in MIRRORED if MIRRORED[k] == MIRRORED.get(key)) or (key,)


def switch_generator(prompt: Prompt, generator: str) -> Prompt:
    return replace(prompt, generator=generator, edits=(*prompt.edits, SWITCH_PREFIX + generator))


def apply_refinement(prompt: Prompt, key: str, intent: Intent, measurements: dict | None = None) -> Prompt:
    """Apply one catalogue edit (or `switch:<name>`) and append its key to the prompt's edit log.

    With the judge's measurements, an edit that has a measured form is sized by them (move the goal to
    the re-located landmark) instead of by its fixed step (x1.35)."""
    if key.startswith(SWITCH_PREFIX):
        return switch_generator(prompt, key[len(SWITCH_PREFIX):])
    ref = BY_KEY[key]
    refined = ref.measured(prompt, measurements) if (ref.measured and measurements) else None
    if refined is None:
        refined = ref.apply(prompt, intent)
    return replace(refined, edits=(*prompt.edits, key))
