"""Step-rate benchmark of the engines, measured side by side in one run.

The machine is shared and noisy, so the candidates are timed in interleaved rounds (each round runs
every candidate once) and the figures that count are ratios of medians from the same run.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import dr_bench  # noqa: F401  (registers the env)
from backends.base import BACKENDS, backend_class, make_backend
from dr_bench.envs.hopper import INIT_QPOS


def _env_rate(make: Callable[[], gym.Env], actions: np.ndarray) -> float:
    """Env steps per second under the given actions, resetting on termination or truncation."""
    env = make()
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return len(actions) / elapsed


def _physics_rate(name: str, options: dict[str, Any], n_steps: int) -> float:
    """Physics steps per second through one ``backend.step(ctrl, n_steps)`` call (no env around it)."""
    sim = make_backend(name, **options)
    sim.set_state(INIT_QPOS, np.zeros(INIT_QPOS.size))
    ctrl = np.zeros(len(sim.actuated_joints))
    start = time.perf_counter()
    sim.step(ctrl, n_steps)
    elapsed = time.perf_counter() - start
    sim.close()
    return n_steps / elapsed


def run_benchmark(env_steps: int = 5000, repeats: int = 3, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Env steps/s of the kit's env on each engine and of Gymnasium's Hopper-v5; raw physics steps/s."""
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (env_steps, 3)).astype(np.float32)
    env_candidates: dict[str, Callable[[], gym.Env]] = {
        "gymnasium_hopper_v5": lambda: gym.make("Hopper-v5"),
        "kit_mujoco": lambda: gym.make("dr_bench/Hopper-v0", backend="mujoco"),
        "kit_pybullet": lambda: gym.make("dr_bench/Hopper-v0", backend="pybullet"),
        "kit_pybullet_no_armature": lambda: gym.make(
            "dr_bench/Hopper-v0", backend="pybullet", backend_options={"emulate_armature": False}
        ),
    }
    physics_candidates = {
        "mujoco": ("mujoco", {}),
        "pybullet": ("pybullet", {}),
        "pybullet_no_armature": ("pybullet", {"emulate_armature": False}),
    }
    env_rates: dict[str, list[float]] = {k: [] for k in env_candidates}
    physics_rates: dict[str, list[float]] = {k: [] for k in physics_candidates}
    rounds = tqdm(range(repeats), desc="benchmark rounds", disable=not progress)
    for _ in rounds:
        for label, make in env_candidates.items():
            env_rates[label].append(_env_rate(make, actions))
        for label, (name, options) in physics_candidates.items():
            physics_rates[label].append(_physics_rate(name, options, 4 * env_steps))
    env_median = {k: float(np.median(v)) for k, v in env_rates.items()}
    physics_median = {k: float(np.median(v)) for k, v in physics_rates.items()}
    return {
        "command": f"dr-bench backends --bench --steps {env_steps} --repeats {repeats}",
        "method": (
            f"{repeats} interleaved rounds of {env_steps} env steps under uniform random actions "
            "(reset on termination); medians. Physics rate: one backend.step call of "
            f"{4 * env_steps} physics steps from the initial pose under zero control."
        ),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "versions": {name: backend_class(name).version() for name in BACKENDS} | {"gymnasium": gym.__version__},
        "env_steps_per_s": env_median,
        "env_steps_per_s_rounds": env_rates,
        "physics_steps_per_s": physics_median,
        "ratios": {
            "kit_mujoco / gymnasium_hopper_v5": env_median["kit_mujoco"] / env_median["gymnasium_hopper_v5"],
            "kit_pybullet / kit_mujoco": env_median["kit_pybullet"] / env_median["kit_mujoco"],
            "kit_pybullet_no_armature / kit_mujoco": env_median["kit_pybullet_no_armature"] / env_median["kit_mujoco"],
        },
        "targets": {"kit_mujoco / gymnasium_hopper_v5": 0.9, "kit_pybullet / kit_mujoco": 0.5},
    }
