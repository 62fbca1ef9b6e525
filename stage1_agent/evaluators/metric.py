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

from stage1_agent.evaluators.arrival import STALL_M, judge_arrival, plan_shortfall
from stage1_agent.flow import measure_clip
from stage1_agent.intent import Intent, parse_instruction
from stage1_agent.kinematics import limits_for
from stage1_agent.records import Critique, Evaluation, Prompt, Scores, Task, Video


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
    min_translation_support: float = 0.5  # fraction of pairs with measurable expansion needed to judge translation


def _clip01(x: float) -> float:
    return float(np.clip(x, 0.0, 100.0))


def turn_penalties(intent: Intent, turn: float, tolerance: float) -> dict[str, float]:
    """Failure modes (with penalties) of a measured total turn in degrees against the instruction."""
    if intent.turn_sign:
        asked = intent.turn_deg or 90.0
        if intent.turn_any:
            return {"under_turn": 35.0} if abs(turn) < 0.6 * asked else {}
        if np.sign(turn) != intent.turn_sign and abs(turn) > 10.0:
            return {"wrong_turn": 65.0}
        if abs(turn) < (0.2 * asked if intent.turn_explicit else 15.0):
            return {"missing_turn": 62.0}  # no turn where one is asked: fails adherence on its own
        if not intent.turn_explicit:
            return {"over_turn": 30.0} if abs(turn) > 200.0 else {}
        ratio = np.log2(max(abs(turn), 1e-3) / asked)
        if abs(ratio) > tolerance:
            return {"under_turn" if ratio < 0 else "over_turn": min(45.0, 50.0 * (abs(ratio) - tolerance) + 12.0)}
        return {}
    if intent.stay:  # asked not to move: any clear turn fails adherence
        return {"unwanted_turn": 60.0} if abs(turn) > 15.0 else {}
    if abs(turn) > (70.0 if intent.avoid or intent.follow_path else 25.0):
        return {"unwanted_turn": min(45.0, 0.6 * (abs(turn) - 25.0) + 15.0)}
    return {}


class MetricEvaluator:
    """Deterministic PA/PP/VQ from flow measurements and (when present) the rehearsal's physics facts.

    `use_sim_facts=False` judges from pixels alone, which is how its verdicts are checked against the
    simulator's ground truth without the answer leaking in.
    """

    name = "metric"
    rule_based = True  # reads the instruction with `parse_instruction`

    def __init__(self, use_sim_facts: bool = True, thresholds: MetricThresholds | None = None) -> None:
        self.use_sim_facts = use_sim_facts
        self.th = thresholds or MetricThresholds()

    def evaluate(self, task: Task, video: Video, prompt: Prompt) -> Evaluation:
        if not self.use_sim_facts:  # pixels only: nothing the generator reported about its clip is read
            video = Video(video.frames, video.fps, video.generator)
        th = self.th
        intent = parse_instruction(task.instruction)
        lim = limits_for(task.embodiment)
        clip = measure_clip(video.frames, video.fps, lim.fovy_deg)
        yaw = clip.series("yaw")
        exp = clip.series("expansion")
        mag = clip.series("magnitude")
        spread = clip.series("expansion_spread")
        center = clip.series("center_expansion")
        lat = clip.series("lateral_parallax")
        reliable = clip.series("reliable").astype(bool)
        dense = clip.series("dense").astype(bool)
        active = mag > th.active_px
        modes: dict[str, float] = {}  # failure mode -> penalty
        pa = pp = vq = 100.0

        turn = float(np.rad2deg(yaw.sum()))
        moved_fwd = float(exp.sum())
        lateral = float(lat.sum())
        m: dict[str, Any] = {"turn_deg": round(turn, 2), "expansion_sum": round(moved_fwd, 4), "lateral": round(lateral, 2)}

        # --- prompt adherence -----------------------------------------------------------------
        # Pairs too textureless to measure could hide up to omega_max of rotation each: a turn verdict
        # that some turn within that band would clear is abstained from, not charged.
        unc = float(np.rad2deg(np.sum(~reliable) * lim.omega_max / max(video.fps, 1)))
        m["turn_uncertainty_deg"] = round(unc, 1)
        abstained: list[str] = []
        turn_modes = turn_penalties(intent, turn, th.turn_tolerance)
        if turn_modes and unc > 0.0:
            if not all(turn_penalties(intent, t, th.turn_tolerance) for t in np.linspace(turn - unc, turn + unc, 21)):
                abstained += list(turn_modes)
                turn_modes = {}
        modes.update(turn_modes)
        # Translation is only judged when most frames had enough texture to measure expansion.
        support = float(dense.mean()) if dense.size else 0.0
        m["translation_support"] = round(support, 3)
        translation_modes: dict[str, float] = {}
        if intent.forward == 1 and not intent.lateral:
            if moved_fwd < -th.forward_min:
                translation_modes["wrong_direction"] = 60.0
            elif moved_fwd < th.forward_min:
                translation_modes["missing_translation"] = 45.0
        elif intent.forward == -1:
            if moved_fwd > th.forward_min:
                translation_modes["wrong_direction"] = 60.0
            elif moved_fwd > -th.forward_min:
                translation_modes["missing_translation"] = 45.0
        elif intent.forward == 0 and not intent.lateral and abs(moved_fwd) > 2.5 * th.forward_min:
            translation_modes["unwanted_translation"] = 60.0 if intent.stay else 25.0
        if translation_modes and support < th.min_translation_support:
            abstained += list(translation_modes)
        else:
            modes.update(translation_modes)
        m["abstained"] = abstained
        if intent.stay and abs(lateral) >= th.lateral_px:
            modes["unwanted_translation"] = 60.0
        if intent.lateral:
            if np.sign(lateral) != intent.lateral or abs(lateral) < th.lateral_px:
                modes["wrong_direction" if abs(lateral) >= th.lateral_px else "missing_translation"] = 50.0
        peak = float(mag.max()) if mag.size else 0.0
        tail = max(2, int(round(0.08 * len(mag))))
        end_motion = float(mag[-tail:].mean()) if mag.size else 0.0
        m["end_motion_ratio"] = round(end_motion / max(peak, 1e-6), 3)
        if intent.stop and peak > th.active_px and end_motion > th.stop_ratio * peak:
            modes["no_stop"] = 25.0
        if not active.any() and not intent.stay:
            modes["static_video"] = 70.0
        # Visual arrival: where the clip ends relative to the instruction's landmark, seen in its frames.
        arrival = judge_arrival(task, video, prompt, intent)
        for mode, pen in arrival.modes.items():
            modes[mode] = max(modes.get(mode, 0.0), pen)
        m.update(arrival.measurements)
        if arrival.note:
            m["arrival"] = arrival.note
        # A clip that ends short of the landmark AND well short of its own plan did not fail on scale: its
        # route stalled (blocked on the way), so the miss is named for what went wrong and the fix is the
        # route, not the distance. It only renames a miss already charged; acceptance is unchanged.
        shortfall = plan_shortfall(video, prompt, intent)
        m["plan_shortfall_m"] = None if shortfall is None else round(shortfall, 3)
        if shortfall is not None and shortfall > STALL_M:
            missed = [k for k in ("scale_mismatch_short", "target_not_seen") if k in modes]
            if missed:
                modes["route_stalled"] = max(modes.pop(k) for k in missed)

        # --- physical plausibility -------------------------------------------------------------
        fwd_pairs = active & (exp > 0.003)
        zoomness = float(np.median(spread[fwd_pairs])) if fwd_pairs.sum() >= 3 else None
        m["expansion_spread"] = None if zoomness is None else round(zoomness, 3)
        if zoomness is not None and moved_fwd > th.forward_min and zoomness < th.zoom_spread_max:
            modes["zoom_no_parallax"] = 40.0
        yaw_rate = np.abs(np.convolve(yaw, np.ones(3) / 3, mode="same")) * video.fps
        m["max_yaw_rate"] = round(float(yaw_rate.max()) if yaw_rate.size else 0.0, 3)
        if yaw_rate.size and yaw_rate.max() > th.kinematic_margin * lim.omega_max:
            modes["kinematic_limit"] = min(40.0, 20.0 + 20.0 * (yaw_rate.max() / (th.kinematic_margin * lim.omega_max) - 1.0))
        moving_idx = np.flatnonzero(active)
        if moving_idx.size:
            ttc = 1.0 / np.maximum(center * video.fps, 1e-6)
            min_ttc = float(ttc[active & (center > 0)].min()) if np.any(active & (center > 0)) else np.inf
            last = moving_idx[-min(3, moving_idx.size):]
            end_ttc = float(np.median(ttc[last]))
            m["min_ttc_s"], m["end_ttc_s"] = round(min(min_ttc, 99.0), 3), round(min(end_ttc, 99.0), 3)
            if min_ttc < th.ttc_collision_s:
                modes["near_collision"] = 30.0
            if end_ttc < th.ttc_loom_s and "no_stop" in modes:
                modes["looming_without_stopping"] = 25.0
            elif end_ttc < th.ttc_loom_s:
                modes["obstacle_fixation"] = 15.0
        if task.embodiment == "wheeled" and abs(lateral) > th.lateral_px and not intent.lateral:
            modes["nonholonomic_violation"] = 30.0
        if self.use_sim_facts and "collided" in video.info:
            if video.info.get("collided"):
                modes["collision"] = 55.0
            clearance = video.info.get("min_clearance")
            if clearance is not None and np.isfinite(clearance) and clearance < 0.12 and not video.info.get("collided"):
                modes["near_collision"] = max(modes.get("near_collision", 0.0), 25.0)
            m["sim_min_clearance"] = None if clearance is None else round(float(clearance), 3)
        speed_limit = video.info.get("max_speed_fraction")
        if speed_limit is not None and speed_limit > 1.05:
            modes["kinematic_limit"] = max(modes.get("kinematic_limit", 0.0), 25.0)

        # --- visual quality --------------------------------------------------------------------
        residual = float(clip.series("residual").mean()) if clip.pairs else 0.0
        bright = clip.series("brightness")
        # Flicker = brightness that alternates frame to frame; a steady drift (walking into shade) is not flicker.
        d = np.diff(bright)
        flicker = float(np.mean(np.sqrt(np.maximum(0.0, -d[:-1] * d[1:])))) if d.size > 2 else 0.0
        sharp = clip.series("sharpness")
        textured = clip.series("valid_fraction") > 0.05  # blank views (a close wall) say nothing about blur
        ref = sharp[textured] if np.any(textured) else sharp
        sharp_ratio = float(ref.min() / max(np.median(ref[: max(1, len(ref) // 5)]), 1e-6)) if ref.size else 1.0
        jitter = float(np.median(np.abs(np.diff(np.rad2deg(yaw), n=2)))) if yaw.size > 3 else 0.0
        m.update(residual=round(residual, 3), flicker=round(flicker, 3), sharpness_ratio=round(sharp_ratio, 3), jitter_deg=round(jitter, 3))
        if residual > th.residual_ok:
            modes["temporal_incoherence"] = min(45.0, 6.0 * (residual - th.residual_ok) + 10.0)
        if flicker > 2.0:
            modes["flicker"] = min(40.0, 8.0 * (flicker - 2.0) + 10.0)
        if jitter > th.jitter_deg_ok:
            modes["jitter"] = min(35.0, 25.0 * (jitter - th.jitter_deg_ok) + 10.0)
        if sharp_ratio < th.sharpness_ratio_ok:
            modes["low_sharpness"] = min(35.0, 100.0 * (th.sharpness_ratio_ok - sharp_ratio) + 8.0)

        pa_modes = {"wrong_turn", "missing_turn", "under_turn", "over_turn", "unwanted_turn", "wrong_direction",
                    "missing_translation", "unwanted_translation", "no_stop", "static_video",
                    "scale_mismatch_short", "scale_mismatch_long", "target_not_seen", "route_stalled"}
        vq_modes = {"temporal_incoherence", "flicker", "jitter", "low_sharpness"}
        for mode, pen in modes.items():
            if mode in pa_modes:
                pa -= pen
            elif mode in vq_modes:
                vq -= pen
            else:
                pp -= pen
        if "zoom_no_parallax" in modes:
            pa -= 15.0
        scores = Scores(_clip01(pa), _clip01(pp), _clip01(vq))
        ordered = sorted(modes, key=lambda k: -modes[k])
        notes = "; ".join(f"{k} (-{modes[k]:.0f})" for k in ordered) or "no failure mode detected"
        if abstained:  # not enough texture to tell: no penalty, but said out loud
            notes += "; abstained (flow unreliable): " + ", ".join(abstained)
        return Evaluation(scores=scores, critique=Critique(ordered, notes, m), raw="")
