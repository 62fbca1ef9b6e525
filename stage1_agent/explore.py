"""Look before you plan: a target that I_0 does not show is first looked for in a clip the loop renders.

A turn of 60-180 degrees ends facing something that is outside the first view. Instead of guessing the turn,
the loop's first candidate turns in place the instructed way and sweeps the room; the judge's own pixel
reading (paint blobs, `perception.sight`) finds the target in its frames, and the flow's measured yaw up to
that frame says how far round it stands. The route the loop then plans is again one clip from I_0. The
exploration clip is recorded as an iteration (it costs a generation) but is never a candidate.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from stage1_agent.flow import measure_clip
from stage1_agent.intent import Intent
from stage1_agent.kinematics import limits_for
from stage1_agent.perception import camera_for, sight_all
from stage1_agent.records import MotionPlan, Prompt, Task, Video
from stage1_agent.targets import instruction_target
from stage1_agent.vlms.motion_text import describe

EXPLORE = "explore"  # the refinement key of an exploration clip
SWEEP_DEG = 175.0  # how far the exploring turn goes (under 180, so a planner turning the short way keeps the side)
CENTRED_DEG = 20.0  # sightings this close to the image centre are trusted for the bearing (less lens edge)
MIN_FRACTION = 0.0015  # a blob smaller than this share of the image is too small to be the target
UNGROUNDED_TURNS = ("turn_instruction",)  # grounding methods that only read the turn from the words


def exploration(prompt: Prompt, intent: Intent, task: Task) -> Prompt | None:
    """The exploring prompt for a task whose first plan could not see its target, or None."""
    m = prompt.motion
    if intent.moves or not m.grounding_method.startswith(UNGROUNDED_TURNS):
        return None
    if not instruction_target(task.instruction).look:
        return None  # nothing the pixels can find: sweeping would not settle the turn
    sign = 1.0 if m.turn_deg >= 0 else -1.0
    plan = m.with_(turn_deg=sign * SWEEP_DEG, goal_forward_m=0.0, goal_left_m=0.0, forward=0.0, stop=True,
                   grounding=f"exploring: sweep {sign * SWEEP_DEG:+.0f} deg to find the {m.target or 'target'}",
                   grounding_method=m.grounding_method)
    return replace(prompt, text=describe(plan, task.embodiment), motion=plan, edits=(*prompt.edits, EXPLORE))


def turn_to_target(task: Task, video: Video, sign: float) -> tuple[float, str] | None:
    """(turn in degrees from the start heading, how) that faces the instruction's target, read from an
    exploring clip's pixels: where the target's paint is seen, plus the flow's yaw up to that frame."""
    target = instruction_target(task.instruction)
    if not target.look or len(video.frames) < 2:
        return None
    flow = measure_clip(video.frames, video.fps, limits_for(task.embodiment).fovy_deg)
    heading = np.degrees(np.concatenate([[0.0], np.cumsum(flow.series("yaw"))]))  # (T,) + = left
    camera = camera_for(task.embodiment)
    looks = []
    for k in range(0, len(video.frames), 2):
        for s in sight_all(video.frames[k], target.look, camera, limit=2, kind=target.kind):
            if s.area_fraction < MIN_FRACTION:
                continue
            desired = float(heading[k] + s.bearing_deg)
            if desired * sign >= 30.0:  # on the asked side, and a real turn (not what was already ahead)
                looks.append((abs(s.bearing_deg), -s.area_fraction, desired, k))
    if not looks:
        return None
    centred = [look for look in looks if look[0] <= CENTRED_DEG] or looks
    _, _, desired, k = min(centred)
    return desired, f"{target.label} seen in the exploring clip's frame {k}, {desired:+.0f} deg round"


def plan_after_look(plan: MotionPlan, turn_deg: float, how: str) -> MotionPlan:
    return plan.with_(turn_deg=round(turn_deg, 1), goal_forward_m=0.0, goal_left_m=0.0, grounding=how,
                      grounding_method="turn_explored")
