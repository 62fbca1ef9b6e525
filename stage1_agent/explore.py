"""Look before you plan: a target that I_0 does not show is first looked for in a clip the loop renders.

A turn of 60-180 degrees ends facing something that is outside the first view. Instead of guessing the turn,
the loop's first candidate turns in place the instructed way and sweeps the room; the judge's own pixel
reading (paint blobs, `perception.sight`) finds the target in its frames, and the flow's measured yaw up to
that frame says how far round it stands. A route whose goal is round a corner ("... turn left, and stop at
the red marker") first walks ahead as far as I_0's depth shows free floor and turns to look round the
corner; the target is found in those frames and placed with the camera path read from the flow (its
headings, and the floor's travel) and the sighting's floor range. The route the loop then plans is again
one clip from I_0. The exploration clip is recorded as an iteration (it costs a generation) but is never a
candidate.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from stage1_agent.evaluators.arrival import MIN_FRACTION, MIN_RANGE_M, facing_turn, pixel_path
from stage1_agent.evaluators.registration import FirstViewRegistrar, anchored_path
from stage1_agent.flow import YAW_SCALE, measure_clip
from stage1_agent.grounding import start_height
from stage1_agent.intent import Intent, parse_instruction
from stage1_agent.kinematics import limits_for
from stage1_agent.perception import camera_for, lift, sight_all
from stage1_agent.perception.aim import ViewMap
from stage1_agent.records import MotionPlan, Prompt, Task, Video
from stage1_agent.targets import instruction_target, route_side
from stage1_agent.tasks import first_depth, first_image
from stage1_agent.vlms.motion_text import describe

EXPLORE = "explore"  # the refinement key of an exploration clip
SWEEP_DEG = 175.0  # how far the exploring turn goes (under 180, so a planner turning the short way keeps the side)
UNGROUNDED_TURNS = ("turn_instruction",)  # grounding methods that only read the turn from the words
CORNER_GUESSES = ("corner_guess", "u_turn_guess")  # ... that guess a goal round a corner
LOOK_MAX_M = 3.5  # the corner look walks ahead at most this far ...
LOOK_SHORT_M = 0.6  # ... stopping this far before what I_0's depth shows ahead ...
LOOK_TURN_DEG = 100.0  # ... and turns this far the instructed way (a little past square: round the corner)
VIA_MIN_M = 0.5  # a look from closer to the start than this adds no point to pass
GOAL_SIDE_MIN_DEG = 10.0  # a goal round the corner lies at least this far to the asked side of the start heading
# A look's floor ranges come from flat-ground geometry and a camera path read from the flow: a face is taken
# this share of its range nearer than it reads (one in sixteen: a rack's foot at 2.7 m read 0.15 m too far).
LOOK_RANGE_MARGIN = 0.06
FACE_SPAN_M = 3.0  # a solid target's face is kept this far beyond its nearest floor contact (paint high on a far
# upright reads as floor far away)


def exploration(prompt: Prompt, intent: Intent, task: Task) -> Prompt | None:
    """The exploring prompt for a task whose first plan could not see its target, or None."""
    m = prompt.motion
    if not instruction_target(task.instruction).look:
        return None  # nothing the pixels can find: looking would not settle the goal
    if intent.moves:
        return _corner_look(prompt, intent, task) if m.grounding_method.split(":")[0] in CORNER_GUESSES else None
    if not m.grounding_method.startswith(UNGROUNDED_TURNS):
        return None
    sign = 1.0 if m.turn_deg >= 0 else -1.0
    plan = m.with_(turn_deg=sign * SWEEP_DEG, goal_forward_m=0.0, goal_left_m=0.0, forward=0.0, stop=True,
                   grounding=f"exploring: sweep {sign * SWEEP_DEG:+.0f} deg to find the {m.target or 'target'}",
                   grounding_method=m.grounding_method)
    return replace(prompt, text=describe(plan, task.embodiment), motion=plan, edits=(*prompt.edits, EXPLORE))


def _corner_look(prompt: Prompt, intent: Intent, task: Task) -> Prompt | None:
    """Walk ahead over the floor I_0's depth shows free, then turn the instructed way to look round the corner
    (None without a depth image: a photo's warp shows nothing I_0 does not)."""
    depth = first_depth(task)
    if depth is None:
        return None
    camera = camera_for(task.embodiment, start_height(task))
    emb = get_embodiment(task.embodiment)
    view = ViewMap.seen_by(lift(depth, camera), camera.height_m, emb.body_height)
    free = view.hit(0.0, emb.radius + 0.1)
    sign = float(route_side(task.instruction) or intent.turn_sign or 1.0)
    corner = view.opening(sign, free)
    # In front of the first way off to that side, or as far as the floor ahead goes
    ahead = max(0.0, min(corner[0] if corner else free, LOOK_MAX_M, free - LOOK_SHORT_M))
    m = prompt.motion
    plan = m.with_(goal_forward_m=round(ahead, 2), goal_left_m=0.0, distance_m=round(ahead, 2), turn_deg=sign * LOOK_TURN_DEG,
                   turn_phase="end", end_heading_deg=sign * LOOK_TURN_DEG, stop=True,
                   grounding=f"exploring: walk {ahead:.1f} m ahead and turn {sign * LOOK_TURN_DEG:+.0f} deg to look for the "
                             f"{m.target or 'target'} round the corner", grounding_method=m.grounding_method)
    return replace(prompt, text=describe(plan, task.embodiment), motion=plan, edits=(*prompt.edits, EXPLORE))


def look_result(task: Task, video: Video, looking: Prompt) -> tuple[MotionPlan, str] | None:
    """What an exploring clip found, as the change to the first plan (goal, turn, method) and how, or None."""
    m = looking.motion
    if m.end_heading_deg is not None:
        found = goal_from_look(task, video, m.distance_m)
        if found is None:
            return None
        (fwd, left), via, seen, how = found
        return MotionPlan(goal_forward_m=round(fwd, 3), goal_left_m=round(left, 3), distance_m=round(math.hypot(fwd, left), 3),
                          via_m=via, seen_m=seen, grounding=how, grounding_method="path_explored"), how
    found_turn = turn_to_target(task, video, 1.0 if m.turn_deg >= 0 else -1.0, m.turn_deg)
    if found_turn is None:
        return None
    return MotionPlan(turn_deg=round(found_turn[0], 1), goal_forward_m=0.0, goal_left_m=0.0, grounding=found_turn[1],
                      grounding_method="turn_explored"), found_turn[1]


Point = tuple[float, float]


def goal_from_look(task: Task, video: Video, walked_m: float
                   ) -> tuple[Point, Point | None, tuple[Point, ...], str] | None:
    """(goal, via, seen, how): the goal (forward, left in the start frame) at the instruction's target as a
    corner look saw it, the closest ranged sighting of its paint (shape-checked, on the side the instructed
    turns go), placed with the camera path the flow reads from the clip's pixels, less the target's standoff;
    where the look stood when it saw it (None near the start); and, for a solid target (a shelf, a pallet),
    its face's floor contact as that sighting shows it, for the planner to keep clear of. The floor between
    the look and the goal was in view, so the route that passes there reaches the goal over floor a camera
    has seen."""
    target = instruction_target(task.instruction)
    if not target.look or len(video.frames) < 2:
        return None
    camera = camera_for(task.embodiment, start_height(task))
    flow = measure_clip(video.frames, video.fps, limits_for(task.embodiment).fovy_deg, camera=(camera.height_m, camera.pitch_deg),
                        yaw_scale=YAW_SCALE.get(task.embodiment, 1.0))
    path = pixel_path(flow.series("yaw"), flow.series("expansion"), flow.series("floor_speed"), walked_m)
    image, depth = first_image(task), first_depth(task)
    if image is not None and depth is not None and image.shape[:2] == depth.shape:
        # Where the look stood: its latest frame that still registers against I_0 (the walk before the turn),
        # the flow's motion after it; the floor flow alone over-reads a walk by up to a fifth.
        path, _ = anchored_path(path, video.frames, FirstViewRegistrar(image, depth, camera), tries=len(video.frames))
    side = float(route_side(task.instruction) or parse_instruction(task.instruction).turn_sign or 1.0)
    looks = []
    for k in range(0, len(video.frames), 2):
        for s in sight_all(video.frames[k], target.look, camera, limit=2, kind=target.kind):
            if s.area_fraction < MIN_FRACTION or s.range_m is None or s.range_m < MIN_RANGE_M:
                continue
            x, y, _, yaw = path[k]
            b = yaw + math.radians(s.bearing_deg)
            near = 1.0 - LOOK_RANGE_MARGIN if target.standoff_m > 0 else 1.0
            rng = max(0.0, near * s.range_m - target.standoff_m)
            goal = (x + rng * math.cos(b), y + rng * math.sin(b))
            if math.degrees(math.atan2(goal[1], goal[0])) * side >= GOAL_SIDE_MIN_DEG:
                face = tuple((round(x + near * r * math.cos(yaw + math.radians(a)), 2),
                              round(y + near * r * math.sin(yaw + math.radians(a)), 2))
                             for a, r in s.contacts if r <= s.range_m + FACE_SPAN_M) if target.standoff_m > 0 else ()
                looks.append((s.range_m, -k, goal, face))
    if not looks:
        return None
    rng, k, goal, face = min(looks)
    x, y = (round(float(v), 2) for v in path[-k, :2])
    via = (x, y) if math.hypot(x, y) >= VIA_MIN_M else None
    return goal, via, face, (f"{target.label} seen in the corner look's frame {-k} from {x:.1f}, {y:+.1f} m, {rng:.1f} m "
                             f"away; goal at {goal[0]:.2f}, {goal[1]:+.2f} m")


SWEEP_READ_RANGE = (0.7, 1.4)  # the sweep's asked turn over the flow's reading, where it is taken as the calibration


def turn_to_target(task: Task, video: Video, sign: float, asked_deg: float = 0.0) -> tuple[float, str] | None:
    """(turn in degrees from the start heading that faces the instruction's target, how), read from an
    exploring clip's pixels: where the target's paint is seen, plus the flow's yaw up to that frame. With the
    sweep's `asked_deg`, the flow's heading is put in the units of an ask: times the asked turn over the
    turn the flow read for the whole sweep (a flow that reads every turn a tenth short, or a generator that
    turns a tenth less than asked, then cost nothing)."""
    target = instruction_target(task.instruction)
    if not target.look or len(video.frames) < 2:
        return None
    flow = measure_clip(video.frames, video.fps, limits_for(task.embodiment).fovy_deg, yaw_scale=YAW_SCALE.get(task.embodiment, 1.0))
    heading = np.degrees(np.concatenate([[0.0], np.cumsum(flow.series("yaw"))]))  # (T,) + = left
    gain = abs(asked_deg) / abs(heading[-1]) if abs(heading[-1]) > 1.0 else 0.0
    if not SWEEP_READ_RANGE[0] <= gain <= SWEEP_READ_RANGE[1]:
        gain = 1.0
    camera = camera_for(task.embodiment)
    looks = [(k, float(heading[k]), sight_all(video.frames[k], target.look, camera, limit=2, kind=target.kind))
             for k in range(0, len(video.frames), 2)]
    found = facing_turn(looks, sign, target.ordinal)
    if found is None:
        return None
    desired, k = found
    desired *= gain
    return desired, f"{target.label} seen in the exploring clip's frame {k}, {desired:+.0f} deg round"


def plan_after_look(plan: MotionPlan, found: MotionPlan) -> MotionPlan:
    """The first plan with what the look found: its goal offset (and for a turn in place, its turn)."""
    turn = found.turn_deg if found.grounding_method == "turn_explored" else plan.turn_deg
    return plan.with_(turn_deg=turn, goal_forward_m=found.goal_forward_m, goal_left_m=found.goal_left_m, via_m=found.via_m,
                      seen_m=found.seen_m,
                      distance_m=found.distance_m if found.grounding_method != "turn_explored" else plan.distance_m,
                      grounding=found.grounding, grounding_method=found.grounding_method)
