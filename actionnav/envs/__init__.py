"""MuJoCo navigation envs (scenes, embodiments, task suite, expert, LeRobot EnvConfig).

Importing this package registers the `actionnav` EnvConfig with LeRobot.
"""

from actionnav.envs.configuration import ActionNavEnvConfig
from actionnav.envs.tasks import NavGoal, NavTask, make_task_suite, make_task_variants

__all__ = ["ActionNavEnvConfig", "NavGoal", "NavTask", "make_task_suite", "make_task_variants"]
