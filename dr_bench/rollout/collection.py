"""Collect transitions from any backend and domain (the target domain stands in for the real robot).

Policies: a saved agent (deterministic or stochastic), ``"random"`` (i.i.d. uniform actions) or
``"smooth"`` (an AR(1) process: a_t = 0.8 a_{t-1} + 0.36 e_t, clipped; it hops around longer than
i.i.d. noise and excites the dynamics at lower frequencies, which calibration needs).

:func:`collect_gym` collects from any registered Gymnasium env with Hopper's layout (11 observations,
3 actions), such as Gymnasium's own ``Hopper-v5``, as a "real" system made outside the kit.
"""

from __future__ import annotations

import json
import os
import sys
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
from dr_bench.names import BUILTIN_POLICIES, MAX_EPISODE_STEPS
from dr_bench.seeds import check_seed
from dr_bench.transitions.npz import Transitions, validate

Policy = Callable[[np.ndarray], np.ndarray]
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


def _policy(policy: str | Path, env: gym.Env, rng: np.random.Generator, deterministic: bool,
            trust_model: bool = False) -> tuple[Policy, Callable[[], None]]:
    """The policy to act with and what resets it at an episode's start."""
    if str(policy) in BUILTIN_POLICIES:
        actor = RandomPolicy(str(policy), rng)
        return actor, actor.reset
    agent = load_agent(policy, env=env, trust_model=trust_model)
    return (lambda obs: agent.act(obs, deterministic=deterministic)), (lambda: None)


def collect(
    backend: str = "mujoco",
    domain: str | Mapping[str, float] = "target",
    policy: str | Path = "random",
    episodes: int = 10,
    seed: int = 0,
    effects: EffectsArg = None,
    deterministic: bool = True,
    max_episode_steps: int = MAX_EPISODE_STEPS,
    backend_options: Mapping[str, Any] | None = None,
    progress: bool = False,
    on_step: Callable[[int, dict[str, Any]], None] | None = None,
    trust_model: bool = False,
    terminate_when_unhealthy: bool = True,
) -> Transitions:
    """Run ``episodes`` episodes and return their transitions (with the full state and provenance).

    ``on_step(episode, row)`` is called after every step with the row's values (for recordings).
    ``policy``: a built-in name or a model (dr-bench, SB3 PPO zip, rl-zoo3 folder; ``trust_model`` lets
    its pickled parts be read). ``terminate_when_unhealthy=False`` runs every episode to
    ``max_episode_steps``, on after the hopper falls (one long recording).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    check_seed(seed)
    effect_values = normalize_effects(effects)
    params = apply_effects(resolve_domain(domain), effect_values)
    env = gym.make(HOPPER_ENV_ID, backend=backend, domain=params, backend_options=dict(backend_options or {}),
                   max_episode_steps=max_episode_steps, terminate_when_unhealthy=terminate_when_unhealthy)
    act, reset_policy = _policy(policy, env, np.random.default_rng(seed), deterministic, trust_model)

    def clipped(obs: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(act(obs), dtype=np.float64), -1.0, 1.0)

    rows: dict[str, list[np.ndarray]] = {k: [] for k in ROW_KEYS}
    returns = []
    try:
        for episode in tqdm(range(episodes), disable=not progress, desc=f"collect {backend}", unit="ep"):
            returns.append(_episode(env, clipped, reset_policy, seed, episode, rows, _kit_state, on_step))
    finally:
        env.close()
    arrays = {k: np.stack(v) for k, v in rows.items()}
    meta = {
        "source": "dr-bench collect", "backend": backend, "backend_options": dict(backend_options or {}),
        "domain": params.as_dict(), "effects": effect_values, "policy": str(policy),
        "deterministic": deterministic, "episodes": episodes, "seed": seed, "max_episode_steps": max_episode_steps,
        "terminate_when_unhealthy": terminate_when_unhealthy,
        "return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
    }
    return validate({**arrays, "meta": np.array(json.dumps(meta))})


HOPPER_OBSERVATIONS, HOPPER_ACTIONS, HOPPER_DOFS = 11, 3, 6


def _kit_state(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    return env.unwrapped.state()


def _mujoco_state(env: gym.Env) -> tuple[np.ndarray, np.ndarray] | None:
    """(qpos, qvel) of a MuJoCo env with Hopper's 6 degrees of freedom (``env.unwrapped.data``), else None."""
    data = getattr(env.unwrapped, "data", None)
    qpos, qvel = getattr(data, "qpos", None), getattr(data, "qvel", None)
    if qpos is None or qvel is None or np.shape(qpos) != (HOPPER_DOFS,) or np.shape(qvel) != (HOPPER_DOFS,):
        return None
    return np.array(qpos, dtype=np.float64), np.array(qvel, dtype=np.float64)


def _xml_file_hint(env_kwargs: Mapping[str, Any] | None) -> str:
    """Why a MuJoCo env may not find an ``xml_file`` that exists here: Gymnasium's MujocoEnv reads a
    relative name that starts with neither "." nor "/" from its own assets folder."""
    xml_file = dict(env_kwargs or {}).get("xml_file")
    if isinstance(xml_file, str) and not xml_file.startswith((".", "/")) and Path(xml_file).is_file():
        return f" (Gymnasium reads a relative xml_file from its assets folder: write ./{xml_file} or an absolute path)"
    return ""


#: the render modes that draw offscreen: any other (``human``) opens a window, and without a display GLFW aborts
#: the process (SIGABRT) rather than raise
OFFSCREEN_RENDER_MODES = (None, "rgb_array")


def _check_render_mode(env_kwargs: Mapping[str, Any] | None) -> None:
    mode = dict(env_kwargs or {}).get("render_mode")
    headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if mode not in OFFSCREEN_RENDER_MODES and headless:
        raise ValueError(f"render_mode {mode!r} needs a display, and this machine has none (no DISPLAY); collect "
                         "draws nothing, so leave render_mode out (or use rgb_array)")


def _one_line(exc: BaseException) -> str:
    """An error of the user's env as one line; Gymnasium's own say what they are, others are named by type."""
    text = " ".join(str(exc).split())
    return text if isinstance(exc, (gym.error.Error, ImportError)) else f"{type(exc).__name__}: {text}"


def collect_gym(env_id: str, env_kwargs: Mapping[str, Any] | None = None, policy: str = "smooth", episodes: int = 10,
                seed: int = 0, max_episode_steps: int = MAX_EPISODE_STEPS, progress: bool = False) -> Transitions:
    """Run a built-in policy for ``episodes`` episodes in the Gymnasium env ``env_id`` (made with
    ``env_kwargs``), episode k reset with ``seed + k``; its transitions, with the full state when the env
    is a MuJoCo one (``env.unwrapped.data``), observations only otherwise. ValueError for an env whose
    spaces are not Hopper's."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if policy not in BUILTIN_POLICIES:
        raise ValueError(f"policy for a Gymnasium env must be one of {', '.join(BUILTIN_POLICIES)}, got {policy!r}")
    check_seed(seed)
    _check_render_mode(env_kwargs)
    try:
        env = gym.make(env_id, max_episode_steps=max_episode_steps, **dict(env_kwargs or {}))
    except Exception as exc:  # the user's env and keywords: unknown id or module, bad keyword or value, missing file
        raise ValueError(f"cannot make Gymnasium env {env_id!r}: {_one_line(exc)}{_xml_file_hint(env_kwargs)}") \
            from None
    try:
        obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
        if obs_shape != (HOPPER_OBSERVATIONS,) or act_shape != (HOPPER_ACTIONS,):
            raise ValueError(f"Gymnasium env {env_id!r} has observations of shape {obs_shape} and actions of shape "
                             f"{act_shape}; Hopper's are ({HOPPER_OBSERVATIONS},) and ({HOPPER_ACTIONS},)")
        low, high = env.action_space.low, env.action_space.high
        actor = RandomPolicy(policy, np.random.default_rng(seed))

        def act(obs: np.ndarray) -> np.ndarray:  # the policies act in [-1, 1]; mapped onto the env's bounds
            return low + (np.clip(actor(obs), -1.0, 1.0) + 1.0) * (high - low) / 2.0

        rows: dict[str, list[np.ndarray]] = {k: [] for k in ROW_KEYS}
        has_state = _mujoco_state(env) is not None
        try:
            returns = [_episode(env, act, actor.reset, seed, episode, rows, _mujoco_state if has_state else None)
                       for episode in tqdm(range(episodes), disable=not progress, desc=f"collect {env_id}", unit="ep")]
        except (TypeError, ValueError, ArithmeticError) as exc:  # keywords the env took but cannot step with
            raise ValueError(f"Gymnasium env {env_id!r} failed to run: {_one_line(exc)}") from None
    finally:
        env.close()
    arrays = {k: np.stack(v) for k, v in rows.items() if v}
    meta = {"source": f"gymnasium:{env_id}", "env_kwargs": dict(env_kwargs or {}), "policy": policy,
            "episodes": episodes, "seed": seed, "max_episode_steps": max_episode_steps, "has_state": has_state,
            "return_mean": float(np.mean(returns)), "return_std": float(np.std(returns))}
    return validate({**arrays, "meta": np.array(json.dumps(meta))})


def _episode(env: gym.Env, act: Policy, reset_policy: Callable[[], None], seed: int, episode: int,
             rows: dict[str, list[np.ndarray]],
             state_of: Callable[[gym.Env], tuple[np.ndarray, np.ndarray] | None] | None,
             on_step: Callable[[int, dict[str, Any]], None] | None = None) -> float:
    """Run episode ``episode`` (reset with ``seed + episode``), appending its rows (with the full state
    ``state_of(env)`` gives, none without it); its return."""
    obs, _ = env.reset(seed=seed + episode)
    reset_policy()
    state = state_of(env) if state_of is not None else None
    done, total = False, 0.0
    while not done:
        action = np.asarray(act(obs), dtype=np.float64)
        next_obs, reward, terminated, truncated, info = env.step(action)
        next_state = state_of(env) if state_of is not None else None
        done = terminated or truncated
        values = (obs, action, next_obs, reward, terminated, truncated and not terminated)
        if state is not None:
            values += (*state, *next_state)
        for key, value in zip(ROW_KEYS, values):
            rows[key].append(np.asarray(value))
        if on_step is not None:
            on_step(episode, {"qpos": next_state[0], "qvel": next_state[1], "action": action, "reward": reward,
                              "info": info, "obs": next_obs, "done": done})
        obs, state, total = next_obs, next_state, total + float(reward)
    return total
