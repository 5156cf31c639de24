"""Deterministic evaluation of a policy on the Hopper, many episodes stepped in lockstep.

Episodes run side by side in a small pool of envs so the policy is queried once per step for all of
them (a batched forward pass instead of one per env). Episode ``i`` of an evaluation always starts
from the reset seeded ``seed + i``, so two evaluations with the same seed see the same start states.

The evaluator knows nothing of logging, as Stable-Baselines3's ``evaluate_policy`` with its
``callback``: an :class:`EpisodeObserver` sees every reset, step and episode end (a recording is one
such observer, :class:`dr_bench.recording.RecordingObserver`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import dr_bench  # noqa: F401  (registers the env)
from dr_bench import HOPPER_ENV_ID
from dr_bench.domain.parameters import DomainParameters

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


class EpisodeObserver:
    """What an evaluation shows an observer, episode by episode (hooks that do nothing; override some).

    ``episode`` is the episode's index in the evaluation (its reset seed is ``seed + episode``), ``env``
    the pool env it runs in. Episodes run interleaved: hooks of different episodes alternate."""

    def on_reset(self, episode: int, env: gym.Env, observation: np.ndarray, reset_seed: int) -> None:
        """The episode starts: ``env`` was just reset with ``reset_seed``."""

    def on_step(self, episode: int, env: gym.Env, action: np.ndarray, observation: np.ndarray, reward: float,
                terminated: bool, truncated: bool, info: Mapping[str, Any]) -> None:
        """``env.step(action)`` returned the rest."""

    def on_end(self, episode: int, env: gym.Env, terminated: bool, truncated: bool) -> None:
        """The episode ended (right after its last ``on_step``)."""


class Observers(EpisodeObserver):
    """Several observers of one evaluation (a recording and a video), called in order."""

    def __init__(self, observers: Sequence[EpisodeObserver]) -> None:
        self.observers = list(observers)

    def on_reset(self, *args: Any) -> None:
        for observer in self.observers:
            observer.on_reset(*args)

    def on_step(self, *args: Any) -> None:
        for observer in self.observers:
            observer.on_step(*args)

    def on_end(self, *args: Any) -> None:
        for observer in self.observers:
            observer.on_end(*args)


class Evaluator:
    """A reusable pool of envs on one backend and domain for evaluating policies (envs in rgb_array
    render mode: an observer may draw them; nothing is drawn unless one does)."""

    def __init__(
        self,
        backend: str,
        domain: str | Mapping[str, float] | DomainParameters = "target",
        backend_options: Mapping[str, Any] | None = None,
        pool_size: int = 10,
    ) -> None:
        self.envs = [
            gym.make(HOPPER_ENV_ID, backend=backend, domain=domain, backend_options=backend_options,
                     render_mode="rgb_array")
            for _ in range(pool_size)
        ]

    def evaluate(self, policy: Policy, episodes: int, seed: int = 0,
                 observer: EpisodeObserver | None = None) -> EvalResult:
        """Run ``episodes`` deterministic episodes; ``observer`` (optional) sees each reset, step and end.

        Each step queries ``policy`` once for all running episodes, in the order they started (that
        order decides the float32 rounding of a batched forward pass, so it is kept fixed)."""
        if episodes < 1:
            raise ValueError(f"evaluation needs at least one episode, got {episodes}")
        returns = np.zeros(episodes)
        lengths = np.zeros(episodes, dtype=int)
        next_episode = 0
        running: dict[int, tuple[gym.Env, np.ndarray]] = {}  # episode index -> (env, last observation)
        free = list(self.envs)
        while next_episode < episodes or running:
            while free and next_episode < episodes:
                env = free.pop()
                obs, _ = env.reset(seed=seed + next_episode)
                if observer is not None:
                    observer.on_reset(next_episode, env, obs, seed + next_episode)
                running[next_episode] = (env, obs)
                next_episode += 1
            indices = list(running)
            actions = policy(np.stack([running[i][1] for i in indices]))
            for i, action in zip(indices, actions):
                env = running[i][0]
                obs, reward, terminated, truncated, info = env.step(action)
                returns[i] += reward
                lengths[i] += 1
                if observer is not None:
                    observer.on_step(i, env, action, obs, reward, terminated, truncated, info)
                if terminated or truncated:
                    if observer is not None:
                        observer.on_end(i, env, terminated, truncated)
                    del running[i]
                    free.append(env)
                else:
                    running[i] = (env, obs)
        return EvalResult(returns, lengths)

    def close(self) -> None:
        for env in self.envs:
            env.close()
