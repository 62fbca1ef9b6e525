"""Motion plan <-> prompt wording, shared by the offline prompter and the model-backed ones."""

from __future__ import annotations

from stage1_agent.intent import Intent
from stage1_agent.kinematics import limits_for
from stage1_agent.records import MotionPlan

CAMERA_NAMES = {"g1": "a humanoid robot's head camera (about 1.2 m high, slight walking sway)",
                "wheeled": "a low camera on a wheeled robot (about 0.4 m high, no sideways motion)",
                "drone": "a drone's forward camera (banking into turns)"}
VERBS = {"g1": "walks", "wheeled": "drives", "drone": "flies"}
# Anti-hallucination guardrail (rules.md): the prompt must not invent or alter scene content.
BASE_NEGATIVE = "scene cuts, new objects appearing, morphing geometry, changing layout"


def plan_from_intent(intent: Intent, embodiment: str) -> MotionPlan:
    """The best first guess of the ego-motion the instruction asks for, within the embodiment's limits."""
    lim = limits_for(embodiment)
    forward = float(intent.forward)
    lateral = float(intent.lateral) if lim.vy_mode == "lateral" else 0.0
    if lim.vy_mode == "none" and intent.lateral and intent.forward == 0:
        forward = 0.0  # a differential drive cannot strafe: turn, drive, turn back is a path task
    distance = intent.distance_m if intent.distance_m is not None else (3.0 if (forward or lateral) else 0.0)
    climb = 0.8 * intent.climb if embodiment == "drone" else 0.0
    return MotionPlan(
        forward=forward, lateral=lateral, turn_deg=intent.turn_sign * intent.turn_deg, turn_phase=intent.turn_phase,
        climb_m=climb, distance_m=float(distance), stop=intent.stop, camera="steady",
    )


def describe(plan: MotionPlan, embodiment: str) -> str:
    """Ego-motion only, relative to the first frame; the static scene is never re-described."""
    verb = VERBS[embodiment]
    parts = [f"First-person video from {CAMERA_NAMES[embodiment]}, starting exactly at the first frame."]
    if plan.forward > 0:
        parts.append(f"The camera {verb} steadily forward about {plan.distance_m:.1f} m")
    elif plan.forward < 0:
        parts.append(f"The camera moves backward about {plan.distance_m:.1f} m")
    if plan.lateral:
        parts.append(f"It moves sideways to the {'left' if plan.lateral > 0 else 'right'}")
    if plan.turn_deg:
        when = {"start": "first", "middle": "midway", "end": "near the end", "throughout": "gradually"}[plan.turn_phase]
        parts.append(f"It {when} turns {'left' if plan.turn_deg > 0 else 'right'} by about {abs(plan.turn_deg):.0f} degrees")
    if plan.climb_m:
        parts.append(f"It {'rises' if plan.climb_m > 0 else 'descends'} about {abs(plan.climb_m):.1f} m")
    if plan.speed_scale < 0.9:
        parts.append("at a slow, careful pace")
    if plan.stop:
        parts.append("then decelerates smoothly and stops")
    return " ".join(p.rstrip(".") + "." for p in parts)
