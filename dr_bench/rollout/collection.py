"""Collect transitions from any backend and domain (the target domain stands in for the real robot).

Policies: a saved agent (deterministic or stochastic), ``"random"`` (i.i.d. uniform actions) or
``"smooth"`` (an AR(1) process: a_t = 0.8 a_{t-1} + 0.36 e_t, clipped; it hops around longer than
i.i.d. noise and excites the dynamics at lower frequencies, which calibration needs).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from dr_bench import HOPPER_ENV_ID
from dr_bench.agents import load_agent
from dr_bench.domain.effects import EffectsArg, apply_effects, normalize_effects
from dr_bench.domain.parameters import resolve_domain
from dr_bench.rollout.transitions import Transitions, validate

Policy = Callable[[np.ndarray], np.ndarray]
BUILTIN_POLICIES = ("random", "smooth")
SMOOTH_RHO = 0.8
ROW_KEYS = ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts",
            "infos/qpos", "infos/qvel", "infos/next_qpos", "infos/next_qvel")


class RandomPolicy:
    """The built-in policies: ``random`` (i.i.d. uniform) or ``smooth`` (AR(1)), drawing from ``rng``."""

    def __init__(self, kind: str, rng: np.random.Generator) -> None:
        self.kind, self.rng, self.previous = kind, rng, np.zeros(3)

    def reset(self) -> None:
        self.previous = np.zeros(3)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.kind == "random":
            return self.rng.uniform(-1.0, 1.0, size=3)
        noise = self.rng.normal(0.0, 0.6 * np.sqrt(1 - SMOOTH_RHO**2), size=3)
        self.previous = np.clip(SMOOTH_RHO * self.previous + noise, -1.0, 1.0)
        return self.previous.copy()


def _policy(policy: str | Path, env: gym.Env, rng: np.random.Generator, deterministic: bool
            ) -> tuple[Policy, Callable[[], None]]:
    """The policy to act with and what resets it at an episode's start."""
    if str(policy) in BUILTIN_POLICIES:
        actor = RandomPolicy(str(policy), rng)
        return actor, actor.reset
    agent = load_agent(policy, env=env)
    return (lambda obs: agent.act(obs, deterministic=deterministic)), (lambda: None)


def collect(
    backend: str = "mujoco",
    domain: str | Mapping[str, float] = "target",
    policy: str | Path = "random",
    episodes: int = 10,
    seed: int = 0,
    effects: EffectsArg = None,
    deterministic: bool = True,
    max_episode_steps: int = 1000,
    backend_options: Mapping[str, Any] | None = None,
    progress: bool = False,
    on_step: Callable[[int, dict[str, Any]], None] | None = None,
) -> Transitions:
    """Run ``episodes`` episodes and return their transitions (with the full state and provenance).

    ``on_step(episode, row)`` is called after every step with the row's values (for recordings).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    effect_values = normalize_effects(effects)
    params = apply_effects(resolve_domain(domain), effect_values)
    env = gym.make(HOPPER_ENV_ID, backend=backend, domain=params, backend_options=dict(backend_options or {}),
                   max_episode_steps=max_episode_steps)
    act, reset_policy = _policy(policy, env, np.random.default_rng(seed), deterministic)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ROW_KEYS}
    returns = []
    try:
        for episode in tqdm(range(episodes), disable=not progress, desc=f"collect {backend}", unit="ep"):
            returns.append(_episode(env, act, reset_policy, seed, episode, rows, on_step))
    finally:
        env.close()
    arrays = {k: np.stack(v) for k, v in rows.items()}
    meta = {
        "source": "dr-bench collect", "backend": backend, "backend_options": dict(backend_options or {}),
        "domain": params.as_dict(), "effects": effect_values, "policy": str(policy),
        "deterministic": deterministic, "episodes": episodes, "seed": seed,
        "return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
    }
    return validate({**arrays, "meta": np.array(json.dumps(meta))})


def _episode(env: gym.Env, act: Policy, reset_policy: Callable[[], None], seed: int, episode: int,
             rows: dict[str, list[np.ndarray]], on_step: Callable[[int, dict[str, Any]], None] | None) -> float:
    """Run episode ``episode`` (reset with ``seed + episode``), appending its rows; its return."""
    base = env.unwrapped
    obs, _ = env.reset(seed=seed + episode)
    reset_policy()
    qpos, qvel = base.state()
    done, total = False, 0.0
    while not done:
        action = np.clip(np.asarray(act(obs), dtype=np.float64), -1.0, 1.0)
        next_obs, reward, terminated, truncated, info = env.step(action)
        next_qpos, next_qvel = base.state()
        done = terminated or truncated
        for key, value in zip(ROW_KEYS, (obs, action, next_obs, reward, terminated, truncated and not terminated,
                                         qpos, qvel, next_qpos, next_qvel)):
            rows[key].append(np.asarray(value))
        if on_step is not None:
            on_step(episode, {"qpos": next_qpos, "qvel": next_qvel, "action": action, "reward": reward,
                              "info": info, "obs": next_obs, "done": done})
        obs, qpos, qvel, total = next_obs, next_qpos, next_qvel, total + float(reward)
    return total
