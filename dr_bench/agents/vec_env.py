"""A Gymnasium vector env as Stable-Baselines3's ``VecEnv`` (what the many-env PPO trains in).

Gymnasium's vector envs and SB3's differ in their conventions; this adapter turns one into the other
without copying any env: it needs ``autoreset_mode`` same-step (an ended sub-env is reset within the
step that ended it) and gives SB3 what ``DummyVecEnv`` gives it: one info dict per sub-env, the last
observation of an ended episode in ``info["terminal_observation"]``, ``info["TimeLimit.truncated"]``
when the episode was cut by the time limit and not terminated, and float32 rewards. It records each
finished episode as SB3's ``Monitor`` does (``info["episode"]``: return, length, seconds since the start), so
``env_is_wrapped(Monitor)`` is true and ``evaluate_policy`` scores the episodes' own returns.
"""

from __future__ import annotations

import inspect
import time
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from stable_baselines3.common.monitor import Monitor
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
        # float32 sums of the float32 rewards, as VecMonitor keeps them
        self._returns = np.zeros(self.num_envs, dtype=np.float32)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._start = time.time()

    def reset(self) -> np.ndarray:
        # SB3's seed(s) sets sub-env i's next reset seed to s + i; Gymnasium's reset takes that list.
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.env.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self._returns[:], self._lengths[:] = 0.0, 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        infos = _per_env(info, self.num_envs)
        rewards = rewards.astype(np.float32)
        self._returns += rewards
        self._lengths += 1
        if dones.any():
            final = _per_env(info.get("final_info", {}), self.num_envs)
            for i in np.flatnonzero(dones):
                infos[i] = final[i]
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["episode"] = {"r": self._returns[i], "l": self._lengths[i],  # as VecMonitor records it
                                       "t": round(time.time() - self._start, 6)}
            self._returns[dones], self._lengths[dones] = 0.0, 0
        time_limit = truncated & ~terminated
        for i, one in enumerate(infos):
            one["TimeLimit.truncated"] = bool(time_limit[i])
        return obs, rewards, dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call the vector env's method once, on the sub-envs ``indices`` names: through its ``envs`` keyword
        where it takes one (``set_domain``), else only for all of them; its result once per sub-env named."""
        method = getattr(self.env, method_name)
        targets = [int(i) for i in self._get_indices(indices)]
        if "envs" in inspect.signature(method).parameters:
            result = method(*method_args, envs=None if indices is None else targets, **method_kwargs)
        elif sorted(targets) == list(range(self.num_envs)):
            result = method(*method_args, **method_kwargs)
        else:
            raise ValueError(f"{method_name} acts on every sub-env at once (it takes no envs=), so it cannot be "
                             f"called on sub-envs {targets} alone")
        return [result for _ in targets]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Whether the sub-envs are wrapped with ``wrapper_class``: this adapter records episodes as
        ``Monitor`` does, and every Gymnasium vector wrapper around the vector env wraps them all."""
        wrapped = issubclass(Monitor, wrapper_class) or any(isinstance(layer, wrapper_class) for layer in self._layers())
        return [wrapped for _ in self._get_indices(indices)]

    def _layers(self) -> Iterator[VectorEnv]:
        layer = self.env
        while isinstance(layer, VectorWrapper):
            yield layer
            layer = layer.env
        yield layer

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Each sub-env's frame: the vector env's ``render()`` (one frame per sub-env) when it renders
        ``rgb_array``, else None for each, with SB3's warning (as ``DummyVecEnv``)."""
        if self.render_mode != "rgb_array":
            warnings.warn(f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` to "
                          "obtain images.")
            return [None for _ in range(self.num_envs)]
        frames = self.env.render()
        return list(frames) if frames is not None else [None for _ in range(self.num_envs)]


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
