"""A SyncVectorEnv that exists only between its first use and close().

`create_envs` returns one vector env per task (50 for the G1 suite) and LeRobot evaluates them one
after another. Each holds a (T_ref, 224, 224, 3) reference video, observation buffers and spaces
(~200 MB), so building them lazily and freeing them on close keeps memory at one task's worth. The
async counterpart is LeRobot's own `_LazyAsyncVectorEnv`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
from lerobot.envs.utils import freeze_after_episode_end


class LazySyncVectorEnv:
    """Same surface as the VectorEnv methods lerobot-eval uses: reset/step/call/get_attr/close."""

    def __init__(self, env_fns: list[Callable[[], gym.Env]], observation_space: gym.Space, action_space: gym.Space,
                 metadata: dict[str, Any]) -> None:
        self._env_fns = env_fns
        self._env: gym.vector.SyncVectorEnv | None = None
        self.num_envs = len(env_fns)
        self.single_observation_space = observation_space
        self.single_action_space = action_space
        self.metadata = metadata

    def _ensure(self) -> gym.vector.SyncVectorEnv:
        if self._env is None:
            self._env = gym.vector.SyncVectorEnv(
                [freeze_after_episode_end(fn) for fn in self._env_fns], autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP
            )
        return self._env

    @property
    def observation_space(self) -> gym.Space:
        return self._ensure().observation_space

    @property
    def action_space(self) -> gym.Space:
        return self._ensure().action_space

    @property
    def unwrapped(self) -> LazySyncVectorEnv:
        return self

    def reset(self, **kwargs):
        return self._ensure().reset(**kwargs)

    def step(self, actions):
        return self._ensure().step(actions)

    def call(self, name: str, *args, **kwargs):
        return self._ensure().call(name, *args, **kwargs)

    def get_attr(self, name: str):
        return self._ensure().get_attr(name)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None
