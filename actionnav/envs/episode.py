"""The success rule, shared by the env, the expert, rehearsals and the dataset builder.

Success = inside the goal region (position, and heading / altitude where the task asks for them)
AND stopped (speeds under threshold for STOP_STEPS consecutive steps) AND no collision so far.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from actionnav.envs.tasks import NavGoal
from actionnav.geometry import wrap_angle

STOP_SPEED = 0.05  # m/s, planar (and vertical) speed below which the robot counts as stopped
STOP_OMEGA = 0.1  # rad/s
STOP_STEPS = 3  # consecutive stopped steps inside the goal region


def in_goal(goal: NavGoal, pose: np.ndarray) -> bool:
    """Is `pose` [x, y, z, yaw] inside the goal region?"""
    if math.hypot(pose[0] - goal.position[0], pose[1] - goal.position[1]) > goal.radius:
        return False
    if goal.yaw is not None and abs(wrap_angle(pose[3] - goal.yaw)) > goal.yaw_tolerance:
        return False
    if goal.altitude is not None and abs(pose[2] - goal.altitude) > goal.altitude_tolerance:
        return False
    return True


def is_stopped(body_velocity: np.ndarray) -> bool:
    """`body_velocity` = measured (forward, lateral-or-climb, yaw rate)."""
    return math.hypot(body_velocity[0], body_velocity[1]) < STOP_SPEED and abs(body_velocity[2]) < STOP_OMEGA


@dataclass
class EpisodeMonitor:
    """Accumulates one episode's poses and decides success / failure step by step."""

    goal: NavGoal
    poses: list[np.ndarray] = field(default_factory=list)
    collided: bool = False
    contact_geom: str | None = None
    stopped_in_goal: int = 0
    success_step: int | None = None  # first step at which the success rule held (latched)

    def start(self, pose: np.ndarray) -> None:
        self.poses = [np.asarray(pose, dtype=np.float64).copy()]
        self.collided, self.contact_geom, self.stopped_in_goal, self.success_step = False, None, 0, None

    def update(self, pose: np.ndarray, body_velocity: np.ndarray, collided: bool, contact_geom: str | None = None) -> None:
        self.poses.append(np.asarray(pose, dtype=np.float64).copy())
        if collided and not self.collided:
            self.collided, self.contact_geom = True, contact_geom
        if in_goal(self.goal, pose) and is_stopped(body_velocity):
            self.stopped_in_goal += 1
        else:
            self.stopped_in_goal = 0
        if self.success_step is None and not self.collided and self.stopped_in_goal >= STOP_STEPS:
            self.success_step = len(self.poses) - 1

    @property
    def success(self) -> bool:
        """The rule held at some step before any collision (an env terminates right there)."""
        return self.success_step is not None

    @property
    def reached_goal(self) -> bool:
        """Ends inside the goal region (regardless of stopping or collisions)."""
        return bool(self.poses) and in_goal(self.goal, self.poses[-1])
