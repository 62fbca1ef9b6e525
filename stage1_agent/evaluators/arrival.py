"""Visual arrival: does the clip end where the instruction's landmark is?

The judge looks for the named landmark's colour in the clip's own frames. Seen up close (late in the
clip) its floor range is far more accurate than the first-image estimate the plan was built from, so
each sighting, placed with the clip's camera path, re-locates the landmark; the clip is then judged
by where it stops relative to that. The path is the rehearsal's own (oracle judge) or, from pixels
only, `pixel_path`: the flow's headings with the floor's measured travel. The verdicts are the paper's failure modes:
`scale_mismatch_short` (stopped early), `scale_mismatch_long` (passed it), `target_not_seen`, and for
turns `under_turn` / `over_turn` from where the landmark sits in the last frame; a miss on a route
that stopped well short of its own plan is `route_stalled`. Each comes with a measured correction (a
new goal offset / turn angle in the start frame) the orchestrator may use.
The task's true goal is never read here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from stage1_agent.depth_grounding import ground_in_depth
from stage1_agent.failure_modes import PENALTY, Graded
from stage1_agent.perception.aim import BEYOND_M, ViewMap, beyond, obstacle_depth
from stage1_agent.targets import UNPAINTED, Target, instruction_target, named_turns, on_route_side, resolve_target, route_side
from stage1_agent.intent import Intent
from stage1_agent.evaluators.registration import FirstViewRegistrar, anchored_path
from stage1_agent.perception import Camera, Sighting, camera_for, lift, sight, sight_all
from stage1_agent.records import MotionPlan, Prompt, Task, Video

ARRIVE_TOL_M = 0.6  # stop within this of the re-located goal point
# Landmarks whose stopping spot a flat-ground sighting cannot place: a rack's middle (its paint is on uprights
# along a row, the nearest upright is not where "at the shelf" ends) and a doorway (a frame seen from inside a
# room or along a corridor meets the floor off the spot). A route ending at one is not verified from pixels;
# facing one after a turn in place is.
UNPLACEABLE = ("shelf", "door")
FACING_TOL_DEG = 14.0  # a turn ends facing the landmark when it sits this close to the image centre
MIN_RANGE_M = 0.8  # closer floor contacts are cut off by the image border; not trusted
# A clip ending in the wrong place is charged enough that it cannot be accepted on the other scores.
MISSED_GOAL = Graded(base=62.0, slope=10.0, cap=80.0)  # per metre past ARRIVE_TOL_M
MISSED_FACING = Graded(base=62.0, slope=0.5, cap=80.0)  # per degree past FACING_TOL_DEG


@dataclass
class ArrivalVerdict:
    modes: dict[str, float] = field(default_factory=dict)  # failure mode -> PA penalty
    measurements: dict[str, Any] = field(default_factory=dict)
    note: str = ""


def _start_frame(poses: np.ndarray) -> np.ndarray:
    """(N, 4) world poses -> x fwd, y left, z, yaw relative to the first pose."""
    x0, y0, _, yaw0 = poses[0]
    c, s = math.cos(-yaw0), math.sin(-yaw0)
    d = poses[:, :2] - np.array([x0, y0])
    out = poses.copy()
    out[:, 0] = c * d[:, 0] - s * d[:, 1]
    out[:, 1] = s * d[:, 0] + c * d[:, 1]
    out[:, 3] = np.unwrap(poses[:, 3] - yaw0)
    return out


def judge_arrival(task: Task, video: Video, prompt: Prompt, intent: Intent, stride: int = 2,
                  path: np.ndarray | None = None, first_view: FirstView | None = None) -> ArrivalVerdict:
    """The verdict on where the clip ends; `path` (N, 4) stands in for a rehearsal's camera path when
    the clip has none (`pixel_path`); `first_view` (I_0's RGB and depth, the robot's own) places a landmark
    the clip's pixels cannot (`_judge_from_first_view`)."""
    named = instruction_target(task.instruction)
    if named.noun is None and named.colour is None:  # "walk forward 3 m", "do not move": nothing to arrive at
        return ArrivalVerdict(note="no landmark named: the distance, turn and stop checks judge where it ends")
    poses_raw = video.info.get("poses") if path is None else path
    first = video.frames[0] if len(video.frames) else None
    target = resolve_target(named, first, camera_for(task.embodiment, _start_z(poses_raw, task)))
    has_path = poses_raw is not None and len(poses_raw) == len(video.frames)
    moves = intent.moves
    # Cardboard furniture on a straight route ("head toward the nearest pallet") ends beside its middle, which the
    # floor contact of its nearest cardboard does not place (goods on a rack, a stack turned off the way).
    cardboard = not intent.avoid and target.colour is None and target.kind in UNPAINTED
    if has_path and moves and (not target.look or target.kind in UNPLACEABLE or cardboard) and first_view is not None:
        placed = _judge_from_first_view(task, intent, target, first_view, np.asarray(poses_raw, dtype=np.float64),
                                        video.frames)
        if placed is not None:
            return placed
    if not target.look or not has_path:
        return ArrivalVerdict(modes={"target_unverified": PENALTY["target_unverified"]},
                              note="arrival unverifiable (no landmark it can find in pixels, or no camera path)")
    if moves and target.kind in UNPLACEABLE:
        return ArrivalVerdict(modes={"target_unverified": PENALTY["target_unverified"]},
                              note=f"arrival at a {target.kind} unverifiable from pixels (its middle is not where its paint meets the floor)")
    poses = _start_frame(np.asarray(poses_raw, dtype=np.float64))
    last = len(video.frames) - 1
    idx = sorted(set(range(0, last + 1, stride)) | {last})
    cams = {k: camera_for(task.embodiment, float(poses[k, 2]) if task.embodiment == "drone" else None) for k in idx}
    if moves and target.beyond:
        return _judge_beyond(poses, [(k, sight_all(video.frames[k], target.look, cams[k])) for k in idx], last, target)
    if not moves:
        sign = float(intent.turn_sign or np.sign(poses[last, 3]) or 1.0)
        looks = [(k, float(np.rad2deg(poses[k, 3])), sight_all(video.frames[k], target.look, cams[k], limit=2,
                                                                kind=target.kind)) for k in idx]
        asked = prompt.motion.turn_deg if prompt.motion.goal_forward_m == 0 and prompt.motion.goal_left_m == 0 else None
        return _judge_turn(poses, looks, last, sign, target, asked)
    sightings = []
    for k in idx:
        s = sight(video.frames[k], target.look, cams[k], kind=target.kind)
        if s is not None:
            sightings.append((k, s))
    side = route_side(task.instruction)
    # The prompter's rule, seen from each frame: a landmark against every instructed turn is not the goal.
    sightings = [(k, s) for k, s in sightings if on_route_side(_start_bearing(poses, k, s), side)]
    return _judge_approach(poses, sightings, last, target, onto_way=intent.avoid and target.passing is not None)


@dataclass(frozen=True)
class FirstView:
    """I_0 as the robot has it: its RGB and its head camera's depth (m along the view axis), pixel-aligned."""

    image: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float
    camera: Camera

    @cached_property
    def registrar(self) -> FirstViewRegistrar:
        return FirstViewRegistrar(self.image, self.depth, self.camera)


def _judge_from_first_view(task: Task, intent: Intent, target, first_view: FirstView,
                           poses_raw: np.ndarray, frames: np.ndarray) -> ArrivalVerdict | None:
    """Where a landmark the clip's pixels cannot place (a corridor's or aisle's end, furniture, a rack's middle,
    a doorway, an unpainted obstacle to pass) lies, read by the judge itself from I_0's depth, never from the
    prompt's goal; the clip is then judged by where its own camera path ends relative to that spot. Only for a
    route with no named turn (a straight one, or one past an obstacle): round a corner, I_0 does not show the
    target. Where the clip ends is read from its latest frame that registers against I_0 (`registration`), the
    path's own motion after it added. None when I_0's depth does not settle it (the caller then calls the target
    unverified)."""
    if task.embodiment == "drone" or named_turns(task.instruction) or first_view.image.shape[:2] != first_view.depth.shape:
        return None
    # Where the clip ends, from its late frames registered against I_0 (the flow's path drifts on a long walk).
    poses, anchor = anchored_path(_start_frame(poses_raw), frames, first_view.registrar)
    last = len(poses) - 1
    camera = first_view.camera
    v = ArrivalVerdict(measurements={"registered_frame": anchor})
    if intent.avoid and target.beyond:  # "... stop on the other side": the stretch past the obstacle I_0 shows ahead
        emb = get_embodiment(task.embodiment)
        view = ViewMap.seen_by(lift(first_view.depth, camera), camera.height_m, emb.body_height)
        seen = beyond(view, target.kind or "")
        if seen is None:
            return None
        near, depth = seen
        u, normal = np.array([1.0, 0.0]), np.array([0.0, 1.0])
        lo, hi = _stretch(near + depth, target)
        final = poses[last, :2]
        along, side = float(final @ u), float(final @ normal)
        goal = u * float(np.clip(along, lo, hi)) + normal * float(np.clip(side, -BEYOND_SIDE_M, BEYOND_SIDE_M))
        v.measurements.update(beyond_stretch_m=[round(lo, 3), round(hi, 3)], placed_from="first_view_depth")
        return _charge_miss(v, goal, final, u, 0, f"the stretch {lo:.1f}-{hi:.1f} m past the {target.label} I_0's depth shows",
                            tol_m=STRETCH_TOL_M)
    if intent.avoid:
        return None
    plan = ground_in_depth(MotionPlan(), intent, task, target, first_view.image, first_view.depth, camera)
    if plan is None or plan.goal_forward_m is None or plan.goal_left_m is None:
        return None
    goal = np.array([plan.goal_forward_m, plan.goal_left_m], dtype=np.float64)
    yawf = poses[last, 3]
    v.measurements["placed_from"] = "first_view_depth"
    return _charge_miss(v, goal, poses[last, :2], np.array([math.cos(yawf), math.sin(yawf)]), 0,
                        f"the {target.label} placed from I_0's depth")


def pixel_path(yaw: np.ndarray, expansion: np.ndarray, travel: np.ndarray, length_m: float) -> np.ndarray:
    """(N, 4) camera path (x fwd, y left, 0, yaw) estimated from pixels alone, for a judge that reads no
    generator fact: the heading integrates the flow's yaw of each of the N-1 frame pairs, and each pair's
    forward travel is what the floor's flow measured (metres, `flow.measure_clip` with the camera). Pairs the
    floor could not be read on travel at the median of those that could while the view expands. Only when
    most pairs have no floor reading is the prompt's path length shared out in proportion to the expansion;
    the path is never stretched to end at the plan's goal, so a clip that stalls shows where it stalled."""
    yaw = np.asarray(yaw, dtype=np.float64)
    fwd = np.clip(np.asarray(expansion, dtype=np.float64), 0.0, None)
    travel = np.asarray(travel, dtype=np.float64)
    known = np.isfinite(travel)
    if known.size and known.mean() >= 0.5:
        typical = float(np.median(np.clip(travel[known], 0.0, None)))
        steps = np.where(known, np.clip(travel, 0.0, None), np.where(fwd > 0, typical, 0.0))
    else:
        steps = fwd / fwd.sum() * length_m if fwd.sum() > 0 else np.zeros_like(fwd)
    heading = np.concatenate([[0.0], np.cumsum(yaw)])
    mid = 0.5 * (heading[:-1] + heading[1:])
    xy = np.vstack([[0.0, 0.0], np.cumsum(steps[:, None] * np.stack([np.cos(mid), np.sin(mid)], axis=1), axis=0)])
    return np.column_stack([xy, np.zeros(len(heading)), heading])


def _start_bearing(poses: np.ndarray, k: int, s) -> float:
    """Bearing (deg, + left) of a sighting's floor point from the start pose and heading."""
    if s.range_m is None:
        return float(np.rad2deg(poses[k, 3])) + s.bearing_deg
    x, y = _floor_point(poses[k], s)
    return float(np.rad2deg(math.atan2(y, x)))


def _start_z(poses_raw, task: Task) -> float | None:
    return float(poses_raw[0][2]) if task.embodiment == "drone" and poses_raw is not None and len(poses_raw) else None


def _judge_approach(poses: np.ndarray, sightings: list, last: int, target, onto_way: bool = False) -> ArrivalVerdict:
    """A miss of the re-located landmark; `onto_way` (a marker named after an obstacle gone round: "around the
    cart to the blue marker") judges the stop at the marker taken onto the way past the obstacle, where the
    prompter's plan puts it (`depth_grounding._past_obstacle`), not at the marker off to the side."""
    v = ArrivalVerdict()
    ranged = [(k, s) for k, s in sightings if s.range_m is not None and s.range_m >= MIN_RANGE_M]
    if not sightings:
        v.modes["target_not_seen"] = PENALTY["target_not_seen"]
        v.note = f"{target.label} never in view"
        return v
    if not ranged:
        v.note = f"{target.label} seen but no floor contact measurable; arrival abstained"
        v.measurements["arrival_abstained"] = True
        return v
    k, s = min(ranged, key=lambda ks: (ks[1].range_m, -ks[0]))  # the closest look is the most accurate
    rng = s.range_m - target.standoff_m
    x, y, _, yaw = poses[k]
    b = yaw + math.radians(s.bearing_deg)
    goal = np.array([x + rng * math.cos(b), 0.0 if onto_way else y + rng * math.sin(b)])
    yawf = poses[last, 3]
    forward = np.array([math.cos(yawf), math.sin(yawf)])  # + ahead = goal still ahead of the final pose
    return _charge_miss(v, goal, poses[last, :2], forward, k, f"the re-located {target.label}")


def _charge_miss(v: ArrivalVerdict, goal: np.ndarray, final_xy: np.ndarray, forward: np.ndarray, k: int,
                 where: str, tol_m: float = ARRIVE_TOL_M) -> ArrivalVerdict:
    """Record how far the clip stops from `goal` and charge a scale mismatch beyond `tol_m`."""
    d = goal - final_xy
    ahead = float(d @ forward)
    miss = float(np.linalg.norm(d))
    v.measurements.update(arrival_miss_m=round(miss, 3), arrival_ahead_m=round(ahead, 3),
                          goal_correction=[round(float(goal[0]), 3), round(float(goal[1]), 3)], relocated_from_frame=int(k))
    if miss > tol_m:
        mode = "scale_mismatch_short" if ahead > 0 else "scale_mismatch_long"
        v.modes[mode] = MISSED_GOAL(miss - tol_m)
        v.note = f"{mode}: stops {miss:.2f} m from {where}"
    return v


TRACK_RADIUS_M = 1.5  # a later blob within this of the first sighting's floor point is the same obstacle
BEYOND_TOL_M = 0.6  # what a flat-ground range of the near face and a floor-read path may be off by (the stretch is widened by it)
STRETCH_TOL_M = 0.1  # a stop this far outside the widened stretch is a miss
# ... and it may end this far to either side of the line past the obstacle: a route round it ends off the line
# by about the obstacle's half width, and a floor-read path drifts sideways over the detour.
BEYOND_SIDE_M = 0.8
# Where the words say how far past it to stop, the stretch is this far either side of that (with STRETCH_TOL_M, a
# stop read within 0.8 m arrives): on train and val the judge read true stops up to 0.84 m and false ones from
# 0.90 m off the stated distance, most true ones within 0.75 m.
STATED_TOL_M = 0.7


def _stretch(far: float, target) -> tuple[float, float]:
    """Where along the way in a route past an obstacle whose far face is `far` m in may stop: about the
    distance the words state, else anywhere in the stretch such routes end in (BEYOND_M), widened by what a
    pixel range can tell."""
    if target.past_m is not None:
        return far + target.past_m - STATED_TOL_M, far + target.past_m + STATED_TOL_M
    return far + BEYOND_M[0] - BEYOND_TOL_M, far + BEYOND_M[1] + BEYOND_TOL_M


def _floor_point(pose: np.ndarray, s) -> np.ndarray:
    b = pose[3] + math.radians(s.bearing_deg)
    return np.array([pose[0] + s.range_m * math.cos(b), pose[1] + s.range_m * math.sin(b)])


def _judge_beyond(poses: np.ndarray, per_frame: list, last: int, target) -> ArrivalVerdict:
    """'... and stop on the other side' of an obstacle: re-locate its near face from the clip's closest
    look (tracking the blob first seen, so another brown thing later in view is not taken for it), then
    check the clip stops past it, BEYOND_M beyond its far face along the way in."""
    v = ArrivalVerdict()
    if not any(found for _, found in per_frame):
        v.modes["target_not_seen"] = PENALTY["target_not_seen"]
        v.note = f"{target.label} never in view"
        return v
    anchor = None
    track = []
    for k, found in per_frame:
        ranged = [s for s in found if s.range_m is not None and s.range_m >= MIN_RANGE_M]
        if not ranged:
            continue
        if anchor is None:
            anchor = _floor_point(poses[k], ranged[0])  # the largest blob of the first ranged look
        pts = [(float(np.linalg.norm(_floor_point(poses[k], s) - anchor)), s) for s in ranged]
        dist, s = min(pts, key=lambda p: p[0])
        if dist <= TRACK_RADIUS_M:
            track.append((k, s))
    if not track:
        v.note = f"{target.label} seen but no floor contact measurable; arrival abstained"
        v.measurements["arrival_abstained"] = True
        return v
    k, s = min(track, key=lambda ks: (ks[1].range_m, -ks[0]))
    # The way in is the obstacle's direction as first seen (a close look from beside it sees a side face);
    # the closest look fixes how far along that line its near face is. A stop outside the stretch the words
    # allow (`_stretch`) is charged against the stretch's nearer end.
    u = anchor - poses[0, :2]
    u = u / max(float(np.linalg.norm(u)), 1e-6)
    far = float((_floor_point(poses[k], s) - poses[0, :2]) @ u) + obstacle_depth(target.kind or "")
    lo, hi = _stretch(far, target)
    final = poses[last, :2] - poses[0, :2]
    along = float(final @ u)
    normal = np.array([-u[1], u[0]])
    side = float(final @ normal)
    v.measurements["beyond_stretch_m"] = [round(lo, 3), round(hi, 3)]
    goal = poses[0, :2] + u * float(np.clip(along, lo, hi)) + normal * float(np.clip(side, -BEYOND_SIDE_M, BEYOND_SIDE_M))
    return _charge_miss(v, goal, poses[last, :2], u, k, f"the stretch {lo:.1f}-{hi:.1f} m past the re-located {target.label}",
                        tol_m=STRETCH_TOL_M)


MIN_ASKED_TURN_DEG = 30.0  # "turn left toward X": X lies at least this far round on the asked side ...
MAX_ASKED_TURN_DEG = 195.0  # ... and at most this far (further round it is on the other side)
CENTRED_DEG = 20.0  # sightings this close to the image centre are trusted for the bearing (less lens edge)
MIN_FRACTION = 0.0015  # a blob smaller than this share of the image is too small to be the target


INSTANCE_GAP_DEG = 8.0  # sightings further apart than this in heading (with none between) are two instances


class _Look(NamedTuple):
    """One sighting as a turn reads it; tuples order the most centred first, the larger on a tie."""

    off_centre_deg: float
    neg_area: float
    desired_deg: float  # the turn from the start heading that faces it
    frame: int
    range_m: float | None


def facing_turn(looks: list[tuple[int, float, list[Sighting]]], sign: float,
                ordinal: int | None = None) -> tuple[float, int] | None:
    """(the turn from the start heading that faces the target, the frame that shows it) from each frame's
    (index, heading in degrees, sightings): the sighting nearest the image centre, the larger on a tie, among
    those big enough and, where `sign` is not 0, between MIN_ASKED_TURN_DEG and MAX_ASKED_TURN_DEG round on the
    asked side (what was already ahead is not what "turn left toward X" means). A long target (a rack seen along its side)
    fills the last frame with paint whose middle is not where it is; where it crossed the image centre is.
    With an `ordinal` ("the nearest pallet": 0) the sightings are first grouped into instances by heading and
    only the instance of that rank by floor range is kept. The sweep that looks for the target and the judge
    of a turn read it this one way."""
    cands = []
    for k, heading, found in looks:
        for s in found:
            desired = heading + s.bearing_deg
            if s.area_fraction >= MIN_FRACTION and (not sign or MIN_ASKED_TURN_DEG <= desired * sign <= MAX_ASKED_TURN_DEG):
                cands.append(_Look(abs(s.bearing_deg), -s.area_fraction, desired, k, s.range_m))
    if ordinal is not None:
        cands = _ranked_instance(cands, ordinal)
    if not cands:
        return None
    best = min([c for c in cands if c.off_centre_deg <= CENTRED_DEG] or cands)
    return best.desired_deg, best.frame


def _ranked_instance(cands: list[_Look], ordinal: int) -> list[_Look]:
    """The sightings of the instance whose nearest floor range ranks `ordinal` (the farthest where fewer are
    seen); instances are runs of sightings by heading with gaps under INSTANCE_GAP_DEG. Unranged sightings only
    where none has a range."""
    ranged = sorted((c for c in cands if c.range_m is not None), key=lambda c: c.desired_deg)
    if not ranged:
        return cands
    groups: list[list[_Look]] = [[ranged[0]]]
    for c in ranged[1:]:
        if c.desired_deg - groups[-1][-1].desired_deg > INSTANCE_GAP_DEG:
            groups.append([])
        groups[-1].append(c)
    groups.sort(key=lambda g: min(c.range_m for c in g))
    return groups[min(ordinal, len(groups) - 1)]


def _judge_turn(poses: np.ndarray, looks: list[tuple[int, float, list[Sighting]]], last: int, sign: float,
                target: Target, asked_deg: float | None = None) -> ArrivalVerdict:
    """Whether the clip ends facing the target. The correction it measures (`turn_correction_deg`) is the turn
    to ask for next: the asked turn plus the residual the pixels show (where the target sits from the last
    frames), so a flow that reads every turn a tenth short does not repeat the same ask; without an asked
    turn, the heading read from the flow."""
    label = target.label
    v = ArrivalVerdict()
    turned = float(np.rad2deg(poses[last, 3]))
    found = facing_turn(looks, sign, target.ordinal)
    if found is None:
        # Never in view (occluded, its paint not showing from here, e.g. a rack faced between its uprights):
        # the turn is judged from the instruction by the flow checks alone; charging a turn error here
        # only makes the loop keep turning past a target it cannot see.
        v.measurements.update(turned_deg=round(turned, 1), arrival_abstained=True)
        v.modes["target_unverified"] = PENALTY["target_unverified"]
        v.note = f"{label} never in view; facing it is not verifiable"
        return v
    desired, k = found
    residual = desired - turned
    ask = desired if asked_deg is None else asked_deg + residual
    v.measurements.update(turned_deg=round(turned, 1), turn_correction_deg=round(ask, 1))
    if abs(residual) > FACING_TOL_DEG:
        mode = "under_turn" if abs(desired) > abs(turned) else "over_turn"
        v.modes[mode] = MISSED_FACING(abs(residual) - FACING_TOL_DEG)
        v.note = f"{mode}: {label} faced at {desired:+.0f} deg (frame {k}), the clip ends at {turned:+.0f}"
    return v


STALL_M = 1.0  # a clip ending this much short of its own plan's goal (past any asked stop distance) stalled
# ... and where nothing else checks the route (a target the pixels cannot verify), this much: the floor's flow
# reads a true walk up to 1.43 m short (train and val candidates), so a shorter shortfall alone proves no stall
UNVERIFIED_STALL_M = 2.0


def plan_shortfall(video: Video, prompt: Prompt, intent: Intent, path: np.ndarray | None = None) -> float | None:
    """How far (m) the clip stops short of the goal its own prompt plans (start frame, less the asked
    stopping distance); None when the route does not move or has no planned goal or camera path (`path`
    stands in for a rehearsal's, as in `judge_arrival`). Compares the clip with its prompt only (prompt
    adherence), never with the task's goal."""
    m = prompt.motion
    poses_raw = video.info.get("poses") if path is None else path
    if not intent.moves or m.goal_forward_m is None or m.goal_left_m is None or poses_raw is None or len(poses_raw) < 2:
        return None
    goal = np.array([m.goal_forward_m, m.goal_left_m], dtype=np.float64)
    if float(np.linalg.norm(goal)) < 0.5:
        return None
    final = _start_frame(np.asarray(poses_raw, dtype=np.float64))[-1, :2]
    d = goal - final
    if float(d @ goal) <= 0.0:  # at or past the planned goal
        return 0.0
    return max(0.0, float(np.linalg.norm(d)) - float(m.stop_distance_m or 0.0))


BLOCK_AHEAD_M = 0.35  # what stopped a stalled clip lies this far past its body's edge along its last motion
BLOCK_RUN_M = 0.5  # the last motion's direction: over this much of the path before the end


def stall_block(video: Video, radius_m: float, shortfall: float | None,
                path: np.ndarray | None = None) -> tuple[float, float] | None:
    """Where (forward, left; start frame) the thing that stopped a stalled clip stands: just ahead of where
    its camera path ends, along the way it was last moving; None unless the clip stalled (`plan_shortfall`
    over STALL_M). Reads the same path `plan_shortfall` does: the pixels' own for a judge without facts."""
    poses_raw = video.info.get("poses") if path is None else path
    if shortfall is None or shortfall <= STALL_M or poses_raw is None or len(poses_raw) < 2:
        return None
    xy = _start_frame(np.asarray(poses_raw, dtype=np.float64))[:, :2]
    run = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    back = xy[int(np.searchsorted(run, run[-1] - BLOCK_RUN_M, side="right")) - 1]
    way = xy[-1] - back
    if float(np.linalg.norm(way)) < 0.05:  # the clip never moved: nothing says which way it was blocked
        return None
    point = xy[-1] + way / np.linalg.norm(way) * (radius_m + BLOCK_AHEAD_M)
    return round(float(point[0]), 3), round(float(point[1]), 3)


SIDE_MIN_M = 0.35  # a path this far out to one side of the line while passing went round on that side


def passing_side(path: np.ndarray, side: int) -> tuple[dict[str, float], dict[str, Any]]:
    """`wrong_side` when a route the words send round its obstacle on `side` (+1 left, -1 right) went round
    on the other: its camera path (N, 4; world or start frame) swings out at least SIDE_MIN_M that way and
    less than half as far the asked way. With the swings it measured (m, asked side first)."""
    if not side or path is None or len(path) < 2:
        return {}, {}
    lateral = _start_frame(np.asarray(path, dtype=np.float64))[:, 1] * np.sign(side)
    asked, other = float(max(lateral.max(), 0.0)), float(max(-lateral.min(), 0.0))
    m = {"side_swing_m": [round(asked, 3), round(other, 3)]}
    if other >= SIDE_MIN_M and asked < 0.5 * other:
        return {"wrong_side": PENALTY["wrong_side"]}, m
    return {}, m


def name_stall(modes: dict[str, float], shortfall: float | None) -> None:
    """Name a clip that stopped well short of its own plan (`plan_shortfall` > STALL_M) `route_stalled`:
    it did not fail on scale, its route was blocked on the way, so the fix is the route, not the distance.
    A miss already charged is renamed (its penalty kept). Where the pixels cannot check the target
    (`target_unverified`) a shortfall past UNVERIFIED_STALL_M is the only evidence about the route, and is
    charged as a miss would be: otherwise nothing could be refined and the loop would stop on a blocked route."""
    if shortfall is None or shortfall <= STALL_M:
        return
    missed = [k for k in ("scale_mismatch_short", "target_not_seen") if k in modes]
    if missed:
        modes["route_stalled"] = max(modes.pop(k) for k in missed)
    elif "target_unverified" in modes and shortfall > UNVERIFIED_STALL_M:
        modes["route_stalled"] = MISSED_GOAL(shortfall - UNVERIFIED_STALL_M)
