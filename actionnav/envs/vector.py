"""A SyncVectorEnv that exists only between its first use and close(), and hands out its reference once.

`create_envs` returns one vector env per task (50 for the G1 suite) and LeRobot evaluates them one
after another. Each holds a (T_ref, 224, 224, 3) reference video, observation buffers and spaces
(~200 MB), so building them lazily and freeing them on close keeps memory at one task's worth. The
async counterpart is LeRobot's own `_LazyAsyncVectorEnv`.

A sub-env's reference video is fixed for its life, but a plain SyncVectorEnv copies it into its
buffers twice per step and lerobot-eval converts it to float32 on every step (T_ref x 224 x 224 x 3
values: a third of an episode's time). Here the sub-envs are stepped without it, and every
observation carries one float32 batch of the references, made at the first reset; lerobot-eval's
`.float()` of a float32 array is free. The values are those of the uint8 video (0..255).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from lerobot.envs.utils import freeze_after_episode_end

from actionnav.schema import ENV_REFERENCE_VIDEO


def _without_reference_video(env_fn: Callable[[], gym.Env]) -> gym.Env:
    """A sub-env as the vector env steps it: its observation without the (fixed) reference video."""
    env = env_fn()
    return gym.wrappers.FilterObservation(env, [k for k in env.observation_space.keys() if k != ENV_REFERENCE_VIDEO])


def _float_box(box: spaces.Box, batch: int | None = None) -> spaces.Box:
    shape = box.shape if batch is None else (batch, *box.shape)
    return spaces.Box(0.0, 255.0, shape, dtype=np.float32)


def vector_observation_space(single: spaces.Dict) -> spaces.Dict:
    """A sub-env's observation space as LazySyncVectorEnv hands it out: the reference video in float32.

    Make it once and share it between vector envs: a Box keeps full-size bound arrays (240 MB here).
    """
    return spaces.Dict({**single, ENV_REFERENCE_VIDEO: _float_box(single[ENV_REFERENCE_VIDEO])})


class LazySyncVectorEnv:
    """Same surface as the VectorEnv methods lerobot-eval uses: reset/step/call/get_attr/close."""

    def __init__(self, env_fns: list[Callable[[], gym.Env]], observation_space: gym.Space, action_space: gym.Space,
                 metadata: dict[str, Any]) -> None:
        self._env_fns = env_fns
        self._env: gym.vector.SyncVectorEnv | None = None
        self._reference: np.ndarray | None = None  # (num_envs, T_ref, H, W, 3) float32, made at the first reset
        self.num_envs = len(env_fns)
        self.single_observation_space = observation_space  # from `vector_observation_space`
        self.single_action_space = action_space
        self.metadata = metadata

    def _ensure(self) -> gym.vector.SyncVectorEnv:
        if self._env is None:
            self._env = gym.vector.SyncVectorEnv(
                [freeze_after_episode_end(partial(_without_reference_video, fn)) for fn in self._env_fns],
                autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP,
            )
        return self._env

    def _with_reference(self, observation: dict[str, Any]) -> dict[str, Any]:
        if self._reference is None:
            videos = self._ensure().call("padded_reference")
            self._reference = np.stack(videos).astype(np.float32)
        return {**observation, ENV_REFERENCE_VIDEO: self._reference}

    @property
    def observation_space(self) -> gym.Space:
        inner = self._ensure().observation_space
        box = _float_box(self.single_observation_space[ENV_REFERENCE_VIDEO], self.num_envs)
        return spaces.Dict({**inner, ENV_REFERENCE_VIDEO: box})

    @property
    def action_space(self) -> gym.Space:
        return self._ensure().action_space

    @property
    def unwrapped(self) -> LazySyncVectorEnv:
        return self

    def reset(self, **kwargs):
        observation, info = self._ensure().reset(**kwargs)
        return self._with_reference(observation), info

    def step(self, actions):
        observation, *rest = self._ensure().step(actions)
        return (self._with_reference(observation), *rest)

    def call(self, name: str, *args, **kwargs):
        return self._ensure().call(name, *args, **kwargs)

    def get_attr(self, name: str):
        return self._ensure().get_attr(name)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None
            self._reference = None
