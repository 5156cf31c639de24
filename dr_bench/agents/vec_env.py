"""A Gymnasium vector env as Stable-Baselines3's ``VecEnv`` (what the many-env PPO trains in).

Gymnasium's vector envs and SB3's differ in their conventions; this adapter turns one into the other
without copying any env: it needs ``autoreset_mode`` same-step (an ended sub-env is reset within the
step that ended it) and gives SB3 what ``DummyVecEnv`` gives it: one info dict per sub-env, the last
observation of an ended episode in ``info["terminal_observation"]``, ``info["TimeLimit.truncated"]``
when the episode was cut by the time limit and not terminated, and float32 rewards.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn


class SB3VecEnv(VecEnv):
    """SB3's ``VecEnv`` over a Gymnasium ``VectorEnv`` with same-step autoreset."""

    def __init__(self, env: VectorEnv) -> None:
        if env.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
            raise ValueError("SB3VecEnv needs a vector env with autoreset_mode same_step, got "
                             f"{env.metadata.get('autoreset_mode')}")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        # SB3's seed(s) sets sub-env i's next reset seed to s + i; Gymnasium's reset takes that list.
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.env.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        infos = _per_env(info, self.num_envs)
        if dones.any():
            final = _per_env(info.get("final_info", {}), self.num_envs)
            for i in np.flatnonzero(dones):
                infos[i] = final[i]
                infos[i]["terminal_observation"] = info["final_obs"][i]
        time_limit = truncated & ~terminated
        for i, one in enumerate(infos):
            one["TimeLimit.truncated"] = bool(time_limit[i])
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self.env, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


def _per_env(info: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's dict of arrays (with ``_key`` masks) as one dict per sub-env, as SB3 takes infos."""
    infos: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, values in info.items():
        if key.startswith("_") or key in ("final_obs", "final_info") or isinstance(values, dict):
            continue
        mask = info.get(f"_{key}")
        for i in (range(n) if mask is None else np.flatnonzero(mask)):
            infos[i][key] = values[i]
    return infos
