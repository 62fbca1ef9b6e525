"""Gymnasium env for one navigation task: first-person frames in, normalised (vx, vy, omega) out.

Everything heavy (MuJoCo model, EGL renderer, expert rehearsal, reference video) is built on the
first reset, inside whichever process steps the env: AsyncVectorEnv workers are forkserver children
and must not inherit an OpenGL context.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from actionnav.envs.alignment import ReferenceProgress
from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.episode import EpisodeMonitor
from actionnav.envs.expert import ExpertRollout, run_expert
from actionnav.envs.metrics import episode_metrics, path_length
from actionnav.envs.reference import (
    episode_for_task,
    load_episode_frames,
    pad_video,
    resize_frames,
)
from actionnav.envs.reference_gap import ReferenceGap, check_gap, draw_gap, render_reference
from actionnav.envs.rehearsal import render_route
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import NavTask

from actionnav.schema import (
    ENV_EXPERT_ACTION,
    ENV_LIVE_CAMERA,
    ENV_REFERENCE_CAMERA,
    ENV_REFERENCE_LENGTH,
    ENV_REFERENCE_VIDEO,
    FPS,
    IMAGE_SIZE,
    reference_window_camera,
)

METRICS_FILE = "actionnav_episodes.jsonl"
# Every record names the run (process) that wrote it: the report counts a task's episodes from its latest
# run only, so evaluating into the same folder again replaces results instead of adding to them.
RUN_ID = f"{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}"


class ActionNavEnv(gym.Env):
    """One task; every reset replays it from the same start (the scene is fixed by the task's seed)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(self, task: NavTask, suite: str, episode_length: int = 200, reference_frames: int | None = None,
                 reference_dataset: str | None = None, reference_video: np.ndarray | None = None,
                 metrics_dir: str | None = None, expose_expert_action: bool = False, expose_pose: bool = True,
                 terminate_on_collision: bool = True, image_size: int = IMAGE_SIZE, render_mode: str = "rgb_array",
                 reference_gap: str = "none", reference_gap_seed: int = 0, reference_window: tuple[int, ...] = (),
                 reference_alignment: str = "clock") -> None:
        super().__init__()
        self.gap: ReferenceGap = draw_gap(check_gap(reference_gap), task, reference_gap_seed)
        if not self.gap.is_identity and (reference_video is not None or reference_dataset):
            raise ValueError(f"reference_gap={reference_gap!r} changes the expert rehearsal, but this env's reference "
                             "is a given video (reference_video / reference_dataset), whose gap is its own: "
                             "use reference_gap=none with it")
        self.nav_task = task
        self.suite = suite
        self.embodiment = get_embodiment(task.embodiment)
        self.task = task.task_id
        self.task_description = task.instruction
        self._max_episode_steps = int(min(episode_length, task.max_steps))
        self.reference_frames = int(reference_frames or episode_length)
        self.reference_dataset = reference_dataset
        self.reference_video = reference_video  # (T, H, W, 3) uint8 given directly (e.g. Stage I's output)
        self.expose_expert_action = expose_expert_action  # for the expert-replay reference policy only
        self.expose_pose = expose_pose  # False: agent_pos is zero (no simulator pose for state-reading baselines)
        # Reference frames as cameras, `reference_window` frames ahead of the one the alignment calls "now"
        self.reference_window = tuple(int(k) for k in reference_window)
        if any(k <= 0 for k in self.reference_window):
            raise ValueError(f"reference_window={list(self.reference_window)}: give positive frame offsets (0 is "
                             f"the {ENV_REFERENCE_CAMERA!r} camera itself)")
        self.reference_alignment = reference_alignment
        self.metrics_dir = metrics_dir
        self.terminate_on_collision = terminate_on_collision
        self.image_size = image_size
        self.render_mode = render_mode
        img = (image_size, image_size, 3)
        self.observation_space = spaces.Dict({
            "pixels": spaces.Dict({ENV_LIVE_CAMERA: spaces.Box(0, 255, img, dtype=np.uint8),
                                   ENV_REFERENCE_CAMERA: spaces.Box(0, 255, img, dtype=np.uint8),
                                   **{reference_window_camera(k): spaces.Box(0, 255, img, dtype=np.uint8)
                                      for k in self.reference_window}}),
            "agent_pos": spaces.Box(-np.inf, np.inf, (4,), dtype=np.float32),
            ENV_REFERENCE_VIDEO: spaces.Box(0, 255, (self.reference_frames, *img), dtype=np.uint8),
            ENV_REFERENCE_LENGTH: spaces.Box(0, self.reference_frames, (1,), dtype=np.float32),
            **({ENV_EXPERT_ACTION: spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)} if expose_expert_action else {}),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self._sim: NavSim | None = None
        self._expert: ExpertRollout | None = None
        self._reference: tuple[np.ndarray, int] | None = None
        self._reference_commands: np.ndarray | None = None  # what drove the reference (blind-replay bound)
        self._progress: ReferenceProgress | None = None
        self._monitor = EpisodeMonitor(task.goal)
        self._commands: list[np.ndarray] = []
        self._metrics: dict[str, float] | None = None  # the finished episode's, written once
        self._nonfinite_stops = 0  # control steps stopped because the command was not finite
        self._frame: np.ndarray | None = None
        self._steps = 0

    # ------------------------------------------------------------------ lazy set-up

    def _ensure(self) -> None:
        if self._sim is not None:
            return
        self._sim = NavSim(self.nav_task.scene(), self.embodiment, self.nav_task.start_pose, self.image_size)
        self._expert = run_expert(self.nav_task, sim=self._sim)
        if self.reference_video is not None:
            frames = resize_frames(np.asarray(self.reference_video), self.image_size)
        elif self.reference_dataset:
            root = self.reference_dataset
            frames = resize_frames(load_episode_frames(root, episode_for_task(root, self.nav_task.task_id)),
                                   self.image_size)
        elif self.gap.is_identity:
            frames = render_route(self.nav_task, self._expert.commands, sim=self._sim).frames
        else:
            gapped = render_reference(self.nav_task, self.gap, self.image_size)
            frames, self._reference_commands = gapped.frames, gapped.commands
        self._reference = pad_video(frames, self.reference_frames)
        self._progress = ReferenceProgress(self.reference_alignment, *self._reference)

    def padded_reference(self) -> np.ndarray:
        """(T_ref, H, W, 3) uint8: the reference video every observation of this env carries."""
        self._ensure()
        assert self._reference is not None
        return self._reference[0]

    @property
    def expert(self) -> ExpertRollout:
        self._ensure()
        assert self._expert is not None
        return self._expert

    # ------------------------------------------------------------------ gym API

    def _observation(self) -> dict[str, Any]:
        assert self._sim is not None and self._reference is not None and self._progress is not None
        self._frame = self._sim.render()
        video, n = self._reference
        now = self._progress.update(self._steps, self._frame) if self._steps else self._progress.reset()
        # The aligned reference frame too (and those ahead of it), for policies that take them as cameras.
        cameras = {ENV_REFERENCE_CAMERA: video[now], **{reference_window_camera(k): video[min(now + k, n - 1)]
                                                         for k in self.reference_window}}
        obs = {
            "pixels": {ENV_LIVE_CAMERA: self._frame, **cameras},
            "agent_pos": self._sim.pose.astype(np.float32) if self.expose_pose else np.zeros(4, np.float32),
            ENV_REFERENCE_VIDEO: video,
            ENV_REFERENCE_LENGTH: np.array([n], dtype=np.float32),
        }
        if self.expose_expert_action:  # the reference's command for this step (zero once its route is done)
            commands = self.expert.commands if self._reference_commands is None else self._reference_commands
            step = self._steps
            obs[ENV_EXPERT_ACTION] = (commands[step] if step < len(commands) else np.zeros(3)).astype(np.float32)
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._ensure()
        assert self._sim is not None
        self._sim.reset()
        self._monitor.start(self._sim.pose)
        self._commands, self._steps, self._metrics, self._nonfinite_stops = [], 0, None, 0
        return self._observation(), {"is_success": False, "task_id": self.nav_task.task_id}

    def step(self, action: np.ndarray):
        assert self._sim is not None, "call reset() first"
        a = np.asarray(action, dtype=np.float64).reshape(3)
        # A non-finite value on any axis, or the policy's stop mark for one (-0.0 on every axis), stops the
        # robot on every axis, and is counted.
        if not np.isfinite(a).all() or (not a.any() and np.signbit(a).all()):
            self._nonfinite_stops += 1
            a = np.zeros(3)
        a = np.clip(a, -1.0, 1.0)
        info_step = self._sim.step(a)
        self._commands.append(a)
        self._steps += 1
        self._monitor.update(self._sim.pose, info_step.body_velocity, info_step.collided, info_step.contact_geom)
        success = self._monitor.success
        terminated = success or (self.terminate_on_collision and self._monitor.collided)
        truncated = not terminated and self._steps >= self._max_episode_steps
        info: dict[str, Any] = {"is_success": success, "collided": self._monitor.collided}
        if terminated or truncated:  # once per episode, however often a finished env is stepped again
            if self._metrics is None:
                self._metrics = self._finish(success)
            info.update(self._metrics)
        return self._observation(), float(success), terminated, truncated, info

    def _finish(self, success: bool) -> dict[str, float]:
        """Per-episode metrics (into `info`, and one JSON line in `metrics_dir` when set)."""
        expert = self.expert
        m = episode_metrics(
            success=success, collided=self._monitor.collided, poses=np.array(self._monitor.poses),
            commands=np.array(self._commands), ref_poses=expert.poses, ref_commands=expert.commands,
            ref_length=path_length(expert.poses), goal_radius=self.nav_task.goal.radius, emb=self.embodiment,
        )
        goal = self.nav_task.goal.position
        m["goal_distance_m"] = float(np.hypot(*(self._monitor.poses[-1][:2] - np.asarray(goal))))  # for diagnosis
        m["nonfinite_stops"] = float(self._nonfinite_stops)
        if self._reference_commands is not None:  # the reference's duration over the expert's own
            m["gap_duration_ratio"] = float(len(self._reference_commands) / max(len(expert.commands), 1))
        if self.metrics_dir:
            record = {"run_id": RUN_ID, "task_id": self.nav_task.task_id, "suite": self.suite, "category": self.nav_task.category,
                      "embodiment": self.embodiment.name, "split": self.nav_task.split, **self.gap.record(), **m}
            path = Path(self.metrics_dir)
            path.mkdir(parents=True, exist_ok=True)
            with open(path / METRICS_FILE, "a") as f:  # one short line per write: safe across workers
                f.write(json.dumps(record) + "\n")
        return m

    def render(self) -> np.ndarray:
        self._ensure()
        if self._frame is None:
            assert self._sim is not None
            self._frame = self._sim.render()
        return self._frame

    def close(self) -> None:
        """Free the renderer and the cached rehearsal / reference video (rebuilt on the next reset)."""
        if self._sim is not None:
            self._sim.close()
            self._sim = None
        self._expert, self._reference, self._frame, self._reference_commands = None, None, None, None
        self._progress = None
