"""LeRobot `EnvConfig` for the MuJoCo navigation suites (`--env.type=actionnav`).

Like LIBERO, `create_envs` returns one suite per task category, one vector env per task, so
`lerobot-eval` reports success per category; SR/ATE/DA per suite come from the JSON lines the envs
write into `metrics_dir` (see actionnav.envs.report).
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import _LazyAsyncVectorEnv
from lerobot.utils.constants import ACTION, OBS_STATE

from actionnav import schema
from actionnav.envs.alignment import ALIGNMENTS
from actionnav.envs.gym_env import ActionNavEnv
from actionnav.envs.reference_gap import check_gap
from actionnav.envs.tasks import EPISODE_CAP, NavTask, make_task_suite, suite_categories
from actionnav.envs.vector import LazySyncVectorEnv, vector_observation_space


@EnvConfig.register_subclass("actionnav")
@dataclass
class ActionNavEnvConfig(EnvConfig):
    """Navigation suites: `embodiment` in {g1, wheeled, drone}; `suite` a task category or "all"."""

    task: str | None = None  # unused (tasks come from `suite`); kept for EnvConfig compatibility
    embodiment: str = "g1"
    split: str = "val"  # scene seeds: train | val | test | fresh (only train rooms are in training data)
    suite: str = "all"
    task_ids: list[int] | None = None  # restrict each suite to these task indices
    reference_dataset: str | None = None  # Stage I goal-video dataset root; None: expert rehearsal
    episode_length: int = EPISODE_CAP
    reference_frames: int | None = None  # T_ref of the padded reference video; None: episode_length
    # How the expert-rehearsal reference differs from the world (actionnav.envs.reference_gap):
    # none | appearance | speed | offset | camera | all, drawn per task from (reference_gap_seed, task id)
    reference_gap: str = "none"
    reference_gap_seed: int = 0
    # Reference frames as extra cameras (pixels/reference_plus{k}), k frames ahead of the aligned one, and
    # what aligns it: clock (the step) or thumbnail (a tracker on the live pixels, actionnav.envs.alignment)
    reference_window: list[int] | None = None
    reference_alignment: str = "clock"
    fps: int = schema.FPS
    image_size: int = schema.IMAGE_SIZE
    metrics_dir: str | None = None  # where each finished episode appends its metrics (JSON lines)
    terminate_on_collision: bool = True
    expose_expert_action: bool = False  # adds observation.expert_action, for the nav_replay expert only
    expose_pose: bool = True  # agent_pos (observation.state) is the world pose; False: zeros (see datasets.zero_state)
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            f"pixels/{schema.ENV_LIVE_CAMERA}": schema.LIVE_IMAGE,
            f"pixels/{schema.ENV_REFERENCE_CAMERA}": schema.REFERENCE_IMAGE,
            schema.ENV_REFERENCE_VIDEO: schema.REFERENCE_VIDEO,
            schema.ENV_REFERENCE_LENGTH: schema.REFERENCE_LENGTH,
            schema.ENV_EXPERT_ACTION: schema.EXPERT_ACTION,
        }
    )

    def __post_init__(self) -> None:
        if self.fps != schema.FPS:
            raise ValueError(f"the nav envs run at {schema.FPS} Hz (one reference frame per step), got fps={self.fps}")
        if self.suite != "all" and self.suite not in suite_categories(self.embodiment):
            raise ValueError(f"suite {self.suite!r} is not a category of {self.embodiment}: {suite_categories(self.embodiment)}")
        check_gap(self.reference_gap)
        if self.reference_alignment not in ALIGNMENTS:
            raise ValueError(f"--env.reference_alignment={self.reference_alignment}: choose one of {ALIGNMENTS}")
        window = list(self.reference_window or [])
        if any(int(k) <= 0 for k in window):
            raise ValueError(f"--env.reference_window={window}: give positive frame offsets")
        for k in window:
            self.features_map[f"pixels/{schema.reference_window_camera(k)}"] = schema.reference_window_image(k)
        if self.reference_gap != "none" and self.reference_dataset:
            raise ValueError(f"--env.reference_gap={self.reference_gap} renders the expert's rehearsal under a gap; a "
                             "--env.reference_dataset video already differs from the world: drop one of the two")
        size = self.image_size
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,)),
            f"pixels/{schema.ENV_LIVE_CAMERA}": PolicyFeature(type=FeatureType.VISUAL, shape=(size, size, 3)),
            f"pixels/{schema.ENV_REFERENCE_CAMERA}": PolicyFeature(type=FeatureType.VISUAL, shape=(size, size, 3)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(len(schema.STATE_NAMES),)),
            **{f"pixels/{schema.reference_window_camera(k)}": PolicyFeature(type=FeatureType.VISUAL, shape=(size, size, 3))
               for k in window},
        }

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return {
            "episode_length": self.episode_length,
            "reference_frames": self.reference_frames,
            "reference_dataset": self.reference_dataset,
            "reference_gap": self.reference_gap,
            "reference_gap_seed": self.reference_gap_seed,
            "reference_window": tuple(int(k) for k in self.reference_window or ()),
            "reference_alignment": self.reference_alignment,
            "metrics_dir": self.metrics_dir,
            "terminate_on_collision": self.terminate_on_collision,
            "expose_expert_action": self.expose_expert_action,
            "expose_pose": self.expose_pose,
            "image_size": self.image_size,
            "render_mode": self.render_mode,
        }

    def tasks_by_suite(self) -> dict[str, dict[int, NavTask]]:
        """{category: {task index in its suite: task}} for this embodiment / split / suite / task_ids."""
        cats = suite_categories(self.embodiment) if self.suite == "all" else [self.suite]
        out: dict[str, dict[int, NavTask]] = {}
        for cat in cats:
            tasks = make_task_suite(self.embodiment, self.split, category=cat)
            ids = range(len(tasks)) if self.task_ids is None else [i for i in self.task_ids if 0 <= i < len(tasks)]
            out[cat] = {i: tasks[i] for i in ids}
        return out

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """{suite: {task_idx: VectorEnv of n_envs copies of that task}}, each built on first use."""
        envs: dict[str, dict[int, Any]] = {}
        spaces: tuple[Any, Any, Any] | None = None
        if use_async_envs and n_envs > 1:
            # Workers are forkserver children: preloading the env module in the server once saves
            # every task's workers the multi-second import of LeRobot/torch.
            multiprocessing.set_forkserver_preload(["actionnav.envs.gym_env"])
        for suite, tasks in self.tasks_by_suite().items():
            envs[suite] = {}
            for idx, task in tasks.items():
                fns = [partial(ActionNavEnv, task, suite, **self.gym_kwargs) for _ in range(n_envs)]
                if use_async_envs and n_envs > 1:
                    lazy = _LazyAsyncVectorEnv(fns, *(spaces or (None, None, None)))
                    spaces = spaces or (lazy.observation_space, lazy.action_space, lazy.metadata)
                    envs[suite][idx] = lazy
                else:
                    if spaces is None:
                        probe = fns[0]()
                        spaces = (vector_observation_space(probe.observation_space), probe.action_space,
                                  dict(probe.metadata))
                    envs[suite][idx] = LazySyncVectorEnv(fns, *spaces)
        return envs
