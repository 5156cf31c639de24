"""Deterministic evaluation of a policy on the Hopper, many episodes stepped in lockstep.

Episodes run side by side in a small pool of envs so the policy is queried once per step for all of
them (a batched forward pass instead of one per env). Episode ``i`` of an evaluation always starts
from the reset seeded ``seed + i``, so two evaluations with the same seed see the same start states.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

import dr_bench  # noqa: F401  (registers the env)
from dr_bench import HOPPER_ENV_ID
from dr_bench.domain.parameters import DomainParameters

if TYPE_CHECKING:
    from dr_bench.recording import EpisodeLog

Policy = Callable[[np.ndarray], np.ndarray]  # batch of observations (n, 11) -> actions (n, 3)


@dataclass(frozen=True)
class EvalResult:
    returns: np.ndarray  # [episodes]
    lengths: np.ndarray  # [episodes]

    def summary(self) -> dict[str, float]:
        return {
            "episodes": int(self.returns.size),
            "return_mean": float(self.returns.mean()),
            "return_std": float(self.returns.std()),
            "return_min": float(self.returns.min()),
            "return_max": float(self.returns.max()),
            "length_mean": float(self.lengths.mean()),
            "length_min": int(self.lengths.min()),
            "length_max": int(self.lengths.max()),
        }


class Evaluator:
    """A reusable pool of envs on one backend and domain for evaluating policies."""

    def __init__(
        self,
        backend: str,
        domain: str | Mapping[str, float] | DomainParameters = "target",
        backend_options: Mapping[str, Any] | None = None,
        pool_size: int = 10,
    ) -> None:
        self.envs = [
            gym.make(HOPPER_ENV_ID, backend=backend, domain=domain, backend_options=backend_options)
            for _ in range(pool_size)
        ]

    def evaluate(
        self,
        policy: Policy,
        episodes: int,
        seed: int = 0,
        on_episode: Callable[[EpisodeLog], None] | None = None,
        meta: Mapping[str, Any] | None = None,
    ) -> EvalResult:
        """Run ``episodes`` deterministic episodes. With ``on_episode`` (for recordings), each finished
        episode is also buffered (states, actions, reward terms; see :mod:`dr_bench.recording`) and
        handed to it as an :class:`EpisodeLog` numbered by its index in this evaluation, with ``meta``;
        without it nothing is buffered."""
        if episodes < 1:
            raise ValueError(f"evaluation needs at least one episode, got {episodes}")
        record = on_episode is not None
        if record:
            from dr_bench.recording import EpisodeBuffer

            buffers: dict[int, EpisodeBuffer] = {}
            state = {id(env): env.unwrapped.state for env in self.envs}  # skips the wrappers each step
        returns = np.zeros(episodes)
        lengths = np.zeros(episodes, dtype=int)
        next_episode = 0
        running: dict[int, tuple[gym.Env, np.ndarray]] = {}  # episode index -> (env, last observation)
        free = list(self.envs)
        while next_episode < episodes or running:
            while free and next_episode < episodes:
                env = free.pop()
                obs, _ = env.reset(seed=seed + next_episode)
                if record:
                    buffer = buffers[next_episode] = EpisodeBuffer.for_env(
                        env, next_episode, meta={"reset_seed": seed + next_episode, **dict(meta or {})})
                    buffer.start(*state[id(env)](), observation=obs)
                running[next_episode] = (env, obs)
                next_episode += 1
            indices = list(running)
            actions = policy(np.stack([running[i][1] for i in indices]))
            for i, action in zip(indices, actions):
                env = running[i][0]
                obs, reward, terminated, truncated, info = env.step(action)
                returns[i] += reward
                lengths[i] += 1
                if record:
                    buffers[i].add(action, reward, *state[id(env)](), observation=obs, info=info)
                if terminated or truncated:
                    if record:
                        on_episode(buffers.pop(i).finish(terminated, truncated))
                    del running[i]
                    free.append(env)
                else:
                    running[i] = (env, obs)
        return EvalResult(returns, lengths)

    def close(self) -> None:
        for env in self.envs:
            env.close()
