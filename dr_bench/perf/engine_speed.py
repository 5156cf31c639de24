"""Step rates of the engines, side by side: the kit's env on each engine against Gymnasium's Hopper-v5,
and raw physics steps through the engine seam (``dr-bench perf engines``)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from backends.registry import BACKENDS, backend_class, make_backend
from dr_bench import HOPPER_ENV_ID
from dr_bench.envs.hopper import INIT_QPOS
from dr_bench.perf.timer import interleaved_rounds, machine, medians, ratio_table

ENVS: dict[str, tuple[str, dict[str, Any]]] = {
    "gymnasium_hopper_v5": ("Hopper-v5", {}),
    "kit_mujoco": (HOPPER_ENV_ID, {"backend": "mujoco"}),
    "kit_pybullet": (HOPPER_ENV_ID, {"backend": "pybullet"}),
    "kit_pybullet_no_armature": (HOPPER_ENV_ID, {"backend": "pybullet", "backend_options": {"emulate_armature": False}}),
}
ENGINES: dict[str, tuple[str, dict[str, Any]]] = {
    "mujoco": ("mujoco", {}),
    "pybullet": ("pybullet", {}),
    "pybullet_no_armature": ("pybullet", {"emulate_armature": False}),
}
RATIOS = {
    "kit_mujoco / gymnasium_hopper_v5": ("kit_mujoco", "gymnasium_hopper_v5"),
    "kit_pybullet / kit_mujoco": ("kit_pybullet", "kit_mujoco"),
    "kit_pybullet_no_armature / kit_mujoco": ("kit_pybullet_no_armature", "kit_mujoco"),
}


def env_rate(make: Callable[[], gym.Env], actions: np.ndarray) -> float:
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


def physics_rate(name: str, options: dict[str, Any], n_steps: int) -> float:
    """Physics steps per second through one ``backend.step(ctrl, n_steps)`` call (no env around it)."""
    sim = make_backend(name, **options)
    sim.set_state(INIT_QPOS, np.zeros(INIT_QPOS.size))
    ctrl = np.zeros(len(sim.actuated_joints))
    start = time.perf_counter()
    sim.step(ctrl, n_steps)
    elapsed = time.perf_counter() - start
    sim.close()
    return n_steps / elapsed


def run_engine_benchmark(env_steps: int = 5000, repeats: int = 3, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Env steps/s of the kit's env on each engine and of Gymnasium's Hopper-v5; raw physics steps/s."""
    if env_steps < 100:
        raise ValueError(f"env_steps must be >= 100, got {env_steps}")
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (env_steps, 3)).astype(np.float32)
    candidates = {label: (lambda i=env_id, k=kwargs: env_rate(lambda: gym.make(i, **k), actions))
                  for label, (env_id, kwargs) in ENVS.items()}
    candidates |= {f"physics_{label}": (lambda n=name, o=options: physics_rate(n, o, 4 * env_steps))
                   for label, (name, options) in ENGINES.items()}
    rates = interleaved_rounds(candidates, repeats, desc="engine rounds", progress=progress)
    median = medians(rates)
    return {
        "method": (
            f"{repeats} interleaved rounds of {env_steps} env steps under uniform random actions "
            "(reset on termination); medians. Physics rate: one backend.step call of "
            f"{4 * env_steps} physics steps from the initial pose under zero control."
        ),
        "machine": machine(),
        "versions": {name: backend_class(name).version() for name in BACKENDS} | {"gymnasium": gym.__version__},
        "env_steps_per_s": {k: v for k, v in median.items() if k in ENVS},
        "env_steps_per_s_rounds": {k: v for k, v in rates.items() if k in ENVS},
        "physics_steps_per_s": {k.removeprefix("physics_"): v for k, v in median.items() if k not in ENVS},
        "ratios": ratio_table(median, RATIOS),
        "targets": {"kit_mujoco / gymnasium_hopper_v5": 0.9, "kit_pybullet / kit_mujoco": 0.5},
    }
