"""Offline judge that measures instead of guessing.

PA compares the ego-motion measured with optical flow (turn sign and magnitude, direction of
translation, lateral motion, stopping) with what the instruction asks. PP checks the rehearsal's
collisions when the clip comes from the simulator, the embodiment's kinematic limits, looming
without stopping, zoom-like motion without parallax, and sideways motion of a differential drive.
VQ measures temporal coherence (flow-warp residual, flicker, jitter) and sharpness. Every penalty
names a failure mode, so the orchestrator can target it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from stage1_agent.evaluators.arrival import (FirstView, judge_arrival, name_stall, passing_side, pixel_path, plan_shortfall,
                                             stall_block)
from stage1_agent.failure_modes import BLOCKING, BY_NAME, PENALTY, Graded
from stage1_agent.flow import YAW_SCALE, ClipMotion, measure_clip
from stage1_agent.intent import Intent, parse_instruction
from stage1_agent.kinematics import Limits, limits_for
from stage1_agent.perception import camera_for
from stage1_agent.records import SCORE_KEYS, Critique, Evaluation, Prompt, Scores, Task, Video
from stage1_agent.tasks import first_depth, first_image


@dataclass(frozen=True)
class MetricThresholds:
    active_px: float = 0.25  # flow magnitude (px/frame at 128 px width) that counts as moving
    forward_min: float = 0.15  # summed expansion that counts as translating forward
    zoom_spread_max: float = 0.5  # expansion spread below this = uniform expansion (zoom, no parallax)
    turn_tolerance: float = 0.45  # |log2(measured / asked)| accepted without penalty
    stop_ratio: float = 0.2  # end-of-clip motion / peak motion above this = did not stop
    kinematic_margin: float = 1.2  # yaw rate above margin * omega_max = kinematic violation
    ttc_loom_s: float = 1.2  # time-to-contact with what is straight ahead at the end of motion
    ttc_collision_s: float = 0.4
    lateral_px: float = 15.0  # summed floor-vs-horizon parallax counting as sideways motion
    residual_ok: float = 4.0  # mean photometric error after flow warping (0..255)
    sharpness_ratio_ok: float = 0.3
    jitter_deg_ok: float = 0.5
    min_translation_support: float = 0.5  # fraction of pairs with measured expansion to judge translation
    flicker_ok: float = 2.0  # mean alternating frame-to-frame brightness change (0..255)


# Charges that grow with how far past its threshold a measurement is (fixed charges are the table's).
TURN_SIZE = Graded(base=12.0, slope=50.0, cap=45.0)  # per log2(measured / asked turn) past turn_tolerance
UNWANTED_TURN = Graded(base=15.0, slope=0.6, cap=45.0)  # per degree of turn past 25 (a route along a path)
STRAIGHT_TURN_MAX_DEG = 12.0  # a straight instruction's clip may turn less than this (aiming, gait sway)
STRAIGHT_TURN = Graded(base=62.0, slope=1.0, cap=80.0)  # per degree past it: fails adherence alone
YAW_RATE = Graded(base=20.0, slope=20.0, cap=40.0)  # per fraction of yaw rate over margin * omega_max
INCOHERENCE = Graded(base=10.0, slope=6.0, cap=45.0)  # per unit of warp residual past residual_ok
FLICKER = Graded(base=10.0, slope=8.0, cap=40.0)  # per unit of flicker past flicker_ok
JITTER = Graded(base=10.0, slope=25.0, cap=35.0)  # per degree of jitter past jitter_deg_ok
BLUR = Graded(base=8.0, slope=100.0, cap=35.0)  # per unit of sharpness ratio under sharpness_ratio_ok
# Fixed charges of a mode's other cases than its plain one.
STAY_MOVED = 60.0  # asked not to move: a clear turn or move fails adherence on its own
UNDER_TURN_ANY = 35.0  # either direction will do, but under 60 % of the asked size
OVER_TURN_UNSIZED = 30.0  # no size asked, but past 200 degrees
LATERAL_MISS = 50.0  # sideways motion to the wrong side, or too little of it
SIM_NEAR_MISS = 25.0  # the rehearsal passed within 12 cm of an obstacle
OVERSPEED = 25.0  # the rehearsal ran faster than the embodiment can
ZOOM_PA = 15.0  # a zoom also fakes the forward motion asked for: charged on PA besides its PP penalty


def _clip01(x: float) -> float:
    return float(np.clip(x, 0.0, 100.0))


def _charge_max(modes: dict[str, float], mode: str, penalty: float) -> None:
    """Charge `mode` the larger of the penalty it already has and `penalty` (two checks, one mode)."""
    modes[mode] = max(modes.get(mode, 0.0), penalty)


def turn_penalties(intent: Intent, turn: float, tolerance: float, aim_deg: float = 0.0) -> dict[str, float]:
    """Failure modes (with penalties) of a measured total turn in degrees against the instruction; `aim_deg`
    is the bearing of the prompt's own goal, the turn a straight route needs to face it."""
    if intent.turn_sign:
        asked = intent.turn_deg or 90.0
        if intent.turn_any:
            return {"under_turn": UNDER_TURN_ANY} if abs(turn) < 0.6 * asked else {}
        if np.sign(turn) != intent.turn_sign and abs(turn) > 10.0:
            return {"wrong_turn": PENALTY["wrong_turn"]}
        if abs(turn) < (0.2 * asked if intent.turn_explicit else 15.0):
            return {"missing_turn": PENALTY["missing_turn"]}
        if not intent.turn_explicit:
            return {"over_turn": OVER_TURN_UNSIZED} if abs(turn) > 200.0 else {}
        ratio = np.log2(max(abs(turn), 1e-3) / asked)
        if abs(ratio) > tolerance:
            return {"under_turn" if ratio < 0 else "over_turn": TURN_SIZE(abs(ratio) - tolerance)}
        return {}
    if intent.stay:  # asked not to move: any clear turn fails adherence
        return {"unwanted_turn": STAY_MOVED} if abs(turn) > 15.0 else {}
    if intent.avoid:  # a route round an obstacle ends heading wherever the way past it leads
        return {}
    if intent.follow_path:
        return {"unwanted_turn": UNWANTED_TURN(abs(turn) - 25.0)} if abs(turn) > 70.0 else {}
    if abs(turn - aim_deg) >= STRAIGHT_TURN_MAX_DEG:  # a straight route turning this much more ends elsewhere
        return {"unwanted_turn": STRAIGHT_TURN(abs(turn - aim_deg) - STRAIGHT_TURN_MAX_DEG)}
    return {}


def translation_penalties(intent: Intent, forward: float, forward_min: float) -> dict[str, float]:
    """Failure modes (with penalties) of the summed expansion (+ = forward) against the instruction."""
    if intent.forward == 1 and not intent.lateral:
        if forward < -forward_min:
            return {"wrong_direction": PENALTY["wrong_direction"]}
        if forward < forward_min:
            return {"missing_translation": PENALTY["missing_translation"]}
    elif intent.forward == -1:
        if forward > forward_min:
            return {"wrong_direction": PENALTY["wrong_direction"]}
        if forward > -forward_min:
            return {"missing_translation": PENALTY["missing_translation"]}
    elif intent.forward == 0 and not intent.lateral and abs(forward) > 2.5 * forward_min:
        return {"unwanted_translation": STAY_MOVED if intent.stay else PENALTY["unwanted_translation"]}
    return {}


@dataclass(frozen=True)
class _Clip:
    """One clip as all three scores read it: the task, its prompt, and the ego-motion measured in it."""

    task: Task
    video: Video
    prompt: Prompt
    intent: Intent
    lim: Limits
    flow: ClipMotion
    active: np.ndarray  # (P,) frame pairs whose flow counts as moving
    turn: float  # total yaw, degrees (+ = left)
    forward: float  # summed expansion (+ = forward)
    lateral: float  # summed floor-vs-horizon parallax (+ = left)
    first_view: FirstView | None = None  # I_0's RGB and depth, as the robot has them (None: a photo without depth)


Judged = tuple[dict[str, float], dict[str, Any]]  # failure mode -> penalty, measurements


class MetricEvaluator:
    """Deterministic PA/PP/VQ from flow measurements of the clip's pixels (the offline default judge).

    It reads what a real deployment has: the frames, the instruction and the prompt; `metric-oracle`
    (`OracleMetricEvaluator`) also reads what a simulator rehearsal reports about its own clip.
    """

    name = "metric"
    rule_based = True  # reads the instruction with `parse_instruction`
    use_sim_facts = False  # the loop's safety veto reads a rehearsal's facts only when this is set

    def __init__(self, thresholds: MetricThresholds | None = None) -> None:
        self.th = thresholds or MetricThresholds()
        self._first_views: dict[str, FirstView | None] = {}  # per task: I_0 is the same for all its candidates

    def _first_view(self, task: Task) -> FirstView | None:
        """I_0's RGB and the head camera's depth (what the robot itself has at the start), read once per task."""
        if task.task_id not in self._first_views:
            image, depth = first_image(task), first_depth(task)
            ok = image is not None and depth is not None and image.shape[:2] == depth.shape
            view = FirstView(image, depth, camera_for(task.embodiment)) if ok else None
            self._first_views = {task.task_id: view}  # one task at a time
        return self._first_views[task.task_id]

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        if not self.use_sim_facts:  # pixels only: nothing the generator reported about its clip is read
            video = Video(video.frames, video.fps, video.generator)
        lim = limits_for(task.embodiment)
        cam = camera_for(task.embodiment)
        flow = measure_clip(video.frames, video.fps, lim.fovy_deg,
                            camera=None if task.embodiment == "drone" else (cam.height_m, cam.pitch_deg),
                            yaw_scale=YAW_SCALE.get(task.embodiment, 1.0))
        yaw, exp, lat = (flow.series(k) for k in ("yaw", "expansion", "lateral_parallax"))
        c = _Clip(task, video, prompt, parse_instruction(task.instruction), lim, flow,
                  active=flow.series("magnitude") > self.th.active_px, turn=float(np.rad2deg(yaw.sum())),
                  forward=float(exp.sum()), lateral=float(lat.sum()), first_view=self._first_view(task))
        m: dict[str, Any] = {"turn_deg": round(c.turn, 2), "expansion_sum": round(c.forward, 4),
                             "lateral": round(c.lateral, 2)}
        pa, m_pa = self._adherence(c)
        pp, m_pp = self._plausibility(c, no_stop="no_stop" in pa)
        vq, m_vq = self._quality(c)
        return _verdict({**pa, **pp, **vq}, {**m, **m_pa, **m_pp, **m_vq})

    def _adherence(self, c: _Clip) -> Judged:
        """PA: the measured turn, translation and stop against the instruction, then where the clip ends."""
        th, intent = self.th, c.intent
        modes: dict[str, float] = {}
        # Pairs too textureless to measure could hide up to omega_max of rotation each: a turn verdict
        # that some turn within that band would clear is abstained from, not charged.
        unreliable = ~c.flow.series("reliable").astype(bool)
        unc = float(np.rad2deg(np.sum(unreliable) * c.lim.omega_max / max(c.video.fps, 1)))
        m: dict[str, Any] = {"turn_uncertainty_deg": round(unc, 1)}
        abstained: list[str] = []
        plan = c.prompt.motion
        aim = 0.0 if plan.goal_forward_m is None or plan.goal_left_m is None or plan.goal_forward_m <= 0 else \
            float(np.degrees(np.arctan2(plan.goal_left_m, plan.goal_forward_m)))
        turn_modes = turn_penalties(intent, c.turn, th.turn_tolerance, aim)
        if turn_modes and unc > 0.0:
            band = np.linspace(c.turn - unc, c.turn + unc, 21)
            if not all(turn_penalties(intent, t, th.turn_tolerance, aim) for t in band):
                abstained += list(turn_modes)
                turn_modes = {}
        modes.update(turn_modes)
        # Translation is only judged when most frames had enough texture to measure expansion.
        dense = c.flow.series("dense").astype(bool)
        support = float(dense.mean()) if dense.size else 0.0
        m["translation_support"] = round(support, 3)
        translation_modes = translation_penalties(intent, c.forward, th.forward_min)
        if translation_modes and support < th.min_translation_support:
            abstained += list(translation_modes)
        else:
            modes.update(translation_modes)
        m["abstained"] = abstained
        sideways = abs(c.lateral) >= th.lateral_px
        if intent.stay and sideways:
            modes["unwanted_translation"] = STAY_MOVED
        if intent.lateral and (np.sign(c.lateral) != intent.lateral or not sideways):
            modes["wrong_direction" if sideways else "missing_translation"] = LATERAL_MISS
        mag = c.flow.series("magnitude")
        peak = float(mag.max()) if mag.size else 0.0
        tail = max(2, int(round(0.08 * len(mag))))
        end_motion = float(mag[-tail:].mean()) if mag.size else 0.0
        m["end_motion_ratio"] = round(end_motion / max(peak, 1e-6), 3)
        if intent.stop and peak > th.active_px and end_motion > th.stop_ratio * peak:
            modes["no_stop"] = PENALTY["no_stop"]
        if not c.active.any() and not intent.stay:
            modes["static_video"] = PENALTY["static_video"]
        m.update(_arrival(c, modes))
        return modes, m

    def _plausibility(self, c: _Clip, no_stop: bool) -> Judged:
        """PP: real parallax (not a zoom), yaw rate, time-to-contact with what is ahead, sideways motion of a
        differential drive, and the rehearsal's physics facts."""
        th, fps = self.th, c.video.fps
        modes: dict[str, float] = {}
        m: dict[str, Any] = {}
        exp, spread = c.flow.series("expansion"), c.flow.series("expansion_spread")
        fwd_pairs = c.active & (exp > 0.003)
        zoomness = float(np.median(spread[fwd_pairs])) if fwd_pairs.sum() >= 3 else None
        m["expansion_spread"] = None if zoomness is None else round(zoomness, 3)
        if zoomness is not None and c.forward > th.forward_min and zoomness < th.zoom_spread_max:
            modes["zoom_no_parallax"] = PENALTY["zoom_no_parallax"]
        yaw_rate = np.abs(np.convolve(c.flow.series("yaw"), np.ones(3) / 3, mode="same")) * fps
        m["max_yaw_rate"] = round(float(yaw_rate.max()) if yaw_rate.size else 0.0, 3)
        yaw_limit = th.kinematic_margin * c.lim.omega_max
        if yaw_rate.size and yaw_rate.max() > yaw_limit:
            modes["kinematic_limit"] = YAW_RATE(yaw_rate.max() / yaw_limit - 1.0)
        moving_idx = np.flatnonzero(c.active)
        if moving_idx.size:
            center = c.flow.series("center_expansion")
            ttc = 1.0 / np.maximum(center * fps, 1e-6)
            approaching = c.active & (center > 0)
            min_ttc = float(ttc[approaching].min()) if np.any(approaching) else np.inf
            end_ttc = float(np.median(ttc[moving_idx[-min(3, moving_idx.size):]]))
            m["min_ttc_s"], m["end_ttc_s"] = round(min(min_ttc, 99.0), 3), round(min(end_ttc, 99.0), 3)
            if min_ttc < th.ttc_collision_s:
                modes["near_collision"] = PENALTY["near_collision"]
            if end_ttc < th.ttc_loom_s and no_stop:
                modes["looming_without_stopping"] = PENALTY["looming_without_stopping"]
            elif end_ttc < th.ttc_loom_s:
                modes["obstacle_fixation"] = PENALTY["obstacle_fixation"]
        if c.task.embodiment == "wheeled" and abs(c.lateral) > th.lateral_px and not c.intent.lateral:
            modes["nonholonomic_violation"] = PENALTY["nonholonomic_violation"]
        info = c.video.info
        if self.use_sim_facts and "collided" in info:
            if info.get("collided"):
                modes["collision"] = PENALTY["collision"]
            clearance = info.get("min_clearance")
            near = clearance is not None and np.isfinite(clearance) and clearance < 0.12
            if near and not info.get("collided"):
                _charge_max(modes, "near_collision", SIM_NEAR_MISS)
            m["sim_min_clearance"] = None if clearance is None else round(float(clearance), 3)
        speed_limit = info.get("max_speed_fraction")
        if speed_limit is not None and speed_limit > 1.05:
            _charge_max(modes, "kinematic_limit", OVERSPEED)
        return modes, m

    def _quality(self, c: _Clip) -> Judged:
        """VQ: temporal coherence (flow-warp residual), flicker, jitter and sharpness."""
        th, flow = self.th, c.flow
        residual = float(flow.series("residual").mean()) if flow.pairs else 0.0
        # Flicker = brightness alternating frame to frame; a steady drift (walking into shade) is not flicker.
        d = np.diff(flow.series("brightness"))
        flicker = float(np.mean(np.sqrt(np.maximum(0.0, -d[:-1] * d[1:])))) if d.size > 2 else 0.0
        sharp = flow.series("sharpness")
        textured = flow.series("valid_fraction") > 0.05  # blank views (a close wall) say nothing about blur
        ref = sharp[textured] if np.any(textured) else sharp
        first = ref[: max(1, len(ref) // 5)]
        sharp_ratio = float(ref.min() / max(np.median(first), 1e-6)) if ref.size else 1.0
        yaw = flow.series("yaw")
        jitter = float(np.median(np.abs(np.diff(np.rad2deg(yaw), n=2)))) if yaw.size > 3 else 0.0
        m = {"residual": round(residual, 3), "flicker": round(flicker, 3),
             "sharpness_ratio": round(sharp_ratio, 3), "jitter_deg": round(jitter, 3)}
        modes: dict[str, float] = {}
        if residual > th.residual_ok:
            modes["temporal_incoherence"] = INCOHERENCE(residual - th.residual_ok)
        if flicker > th.flicker_ok:
            modes["flicker"] = FLICKER(flicker - th.flicker_ok)
        if jitter > th.jitter_deg_ok:
            modes["jitter"] = JITTER(jitter - th.jitter_deg_ok)
        if sharp_ratio < th.sharpness_ratio_ok:
            modes["low_sharpness"] = BLUR(th.sharpness_ratio_ok - sharp_ratio)
        return modes, m


def _arrival(c: _Clip, modes: dict[str, float]) -> dict[str, Any]:
    """Visual arrival: charge where the clip ends relative to the instruction's landmark, seen in its
    frames, into `modes`; a miss on a route that stalled short of its own plan is renamed for that."""
    path = None
    if "poses" not in c.video.info and c.task.embodiment != "drone":  # pixels only: the path from the flow
        path = pixel_path(c.flow.series("yaw"), c.flow.series("expansion"), c.flow.series("floor_speed"),
                          c.prompt.motion.distance_m)
    arrival = judge_arrival(c.task, c.video, c.prompt, c.intent, path=path, first_view=c.first_view)
    for mode, pen in arrival.modes.items():
        _charge_max(modes, mode, pen)
    m = dict(arrival.measurements)
    if arrival.note:
        m["arrival"] = arrival.note
    shortfall = plan_shortfall(c.video, c.prompt, c.intent, path=path)
    m["plan_shortfall_m"] = None if shortfall is None else round(shortfall, 3)
    side_modes, side_m = passing_side(path if path is not None else c.video.info.get("poses"), c.intent.pass_side)
    for mode, pen in side_modes.items():
        _charge_max(modes, mode, pen)
    m.update(side_m)
    block = stall_block(c.video, get_embodiment(c.task.embodiment).radius, shortfall, path=path)
    if block is not None:
        m["blocked_at"] = list(block)
    name_stall(modes, shortfall)
    return m


def _verdict(modes: dict[str, float], m: dict[str, Any]) -> Evaluation:
    """Each penalty off the score its failure mode lowers; the critique names the modes, worst first."""
    left = dict.fromkeys(SCORE_KEYS, 100.0)
    for mode, pen in modes.items():
        left[BY_NAME[mode].axis] -= pen
    if "zoom_no_parallax" in modes:
        left["PA"] -= ZOOM_PA
    scores = Scores(**{k: _clip01(v) for k, v in left.items()})
    ordered = sorted(modes, key=lambda k: -modes[k])
    notes = "; ".join(f"{k} (-{modes[k]:.0f})" for k in ordered) or "no failure mode detected"
    if m["abstained"]:  # not enough texture to tell: no penalty, but said out loud
        notes += "; abstained (flow unreliable): " + ", ".join(m["abstained"])
    blocking = [k for k in ordered if k in BLOCKING]
    if blocking:
        notes += f"; not acceptable ({', '.join(blocking)})"
    return Evaluation(scores=scores, critique=Critique(ordered, notes, m, blocking), raw="")


class OracleMetricEvaluator(MetricEvaluator):
    """`metric-oracle`: the metric judge that also reads a rehearsal's facts about its clip (collision and
    clearance met in the true scene, the true camera path, the speed limit), and with which the loop's
    safety veto reads them too. Privileged: every table made with it says `oracle`."""

    name = "metric-oracle"
    use_sim_facts = True
