"""Training-speed benchmark of the agents, measured side by side in one run.

PPO with the kit's MuJoCo env against plain Stable-Baselines3 PPO on Gymnasium's ``Hopper-v5`` with
the same rl-zoo3 hyperparameters (and VecNormalize), and the kit's REINFORCE and A2C against SB3's
A2C (rl-zoo3's Hopper-v4 A2C entry: SB3 defaults with VecNormalize) on the same env. Candidates run
in interleaved rounds; the figures that count are ratios of medians from the same run.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from dr_bench import HOPPER_ENV_ID
from dr_bench.agents import Budget, make_agent


class _Timer:
    """Wall and CPU seconds of a block. On a shared machine the wall rate swings several-fold with
    other processes' load; the process's CPU time (one torch thread, so CPU time ~ wall time when the
    machine is idle) is what the ratios use."""

    def __enter__(self) -> _Timer:
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall, self.cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu

    def rates(self, steps: int) -> tuple[float, float]:
        return steps / self.wall, steps / self.cpu


def _sb3_rate(algo: str, env_id: str, env_kwargs: dict[str, Any], timesteps: int, seed: int) -> tuple[float, float]:
    """Training steps/s (wall, CPU) of plain SB3 (zoo hyperparameters, VecNormalize) on a Gymnasium env id."""
    from stable_baselines3 import A2C, PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from dr_bench.agents.ppo import process_zoo_hyperparams, zoo_hyperparams

    venv = DummyVecEnv([lambda: Monitor(gym.make(env_id, **env_kwargs))])
    if algo == "ppo":
        setup = process_zoo_hyperparams(zoo_hyperparams("Hopper-v4"))
        venv = VecNormalize(venv, **(setup.normalize_kwargs or {}))
        model = PPO(env=venv, seed=seed, verbose=0, device="cpu", **setup.ppo_kwargs)
    else:
        venv = VecNormalize(venv, gamma=0.99)  # rl-zoo3 a2c.yml Hopper-v4: normalize, SB3 defaults
        model = A2C("MlpPolicy", venv, seed=seed, verbose=0, device="cpu")
    with _Timer() as timer:
        model.learn(total_timesteps=timesteps)
    steps = model.num_timesteps
    venv.close()
    return timer.rates(steps)


def _kit_rate(algo: str, backend: str, timesteps: int, seed: int, config: dict[str, Any] | None = None) -> tuple[float, float]:
    """Training steps/s (wall, CPU) of a kit agent on the kit's env."""
    env = gym.make(HOPPER_ENV_ID, backend=backend, domain="source")
    agent = make_agent(algo, env, config, seed=seed)
    with _Timer() as timer:
        agent.learn(Budget(timesteps=timesteps))
    steps = agent.timesteps
    env.close()
    return timer.rates(steps)


def run_agent_benchmark(timesteps: int = 4096, repeats: int = 3, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Training steps per second of each candidate; medians over interleaved rounds and their ratios."""
    if timesteps < 512 or repeats < 1:
        raise ValueError(f"timesteps must be >= 512 (one PPO rollout) and repeats >= 1, got {timesteps}, {repeats}")
    torch.set_num_threads(1)  # the same for every candidate; one core each, as the benchmark grid runs them
    candidates: dict[str, Callable[[], tuple[float, float]]] = {
        "sb3_ppo_gymnasium_hopper_v5": lambda: _sb3_rate("ppo", "Hopper-v5", {}, timesteps, seed),
        "kit_ppo_mujoco": lambda: _kit_rate("ppo", "mujoco", timesteps, seed),
        "kit_ppo_pybullet": lambda: _kit_rate("ppo", "pybullet", timesteps, seed),
        "sb3_a2c_gymnasium_hopper_v5": lambda: _sb3_rate("a2c", "Hopper-v5", {}, timesteps, seed),
        "sb3_a2c_kit_mujoco": lambda: _sb3_rate("a2c", HOPPER_ENV_ID, {"backend": "mujoco"}, timesteps, seed),
        "kit_a2c_mujoco": lambda: _kit_rate("a2c", "mujoco", timesteps, seed),
        "kit_reinforce_mujoco": lambda: _kit_rate("reinforce", "mujoco", timesteps, seed),
    }
    wall_rates: dict[str, list[float]] = {k: [] for k in candidates}
    rates: dict[str, list[float]] = {k: [] for k in candidates}
    for _ in tqdm(range(repeats), desc="agent benchmark rounds", disable=not progress):
        for label, measure in candidates.items():
            wall, cpu = measure()
            wall_rates[label].append(wall)
            rates[label].append(cpu)
    median = {k: float(np.median(v)) for k, v in rates.items()}
    ratios = {
        "kit_ppo_mujoco / sb3_ppo_gymnasium_hopper_v5": median["kit_ppo_mujoco"] / median["sb3_ppo_gymnasium_hopper_v5"],
        "kit_ppo_pybullet / sb3_ppo_gymnasium_hopper_v5": median["kit_ppo_pybullet"] / median["sb3_ppo_gymnasium_hopper_v5"],
        "kit_a2c_mujoco / sb3_a2c_kit_mujoco": median["kit_a2c_mujoco"] / median["sb3_a2c_kit_mujoco"],
        "kit_reinforce_mujoco / sb3_a2c_kit_mujoco": median["kit_reinforce_mujoco"] / median["sb3_a2c_kit_mujoco"],
        "sb3_a2c_kit_mujoco / sb3_a2c_gymnasium_hopper_v5": median["sb3_a2c_kit_mujoco"] / median["sb3_a2c_gymnasium_hopper_v5"],
    }
    return {
        "command": f"dr-bench agents --bench --timesteps {timesteps} --repeats {repeats}",
        "method": (
            f"{repeats} interleaved rounds; each candidate trains a fresh agent for {timesteps} env steps "
            "(seed 0, torch 1 thread, source domain for kit envs); steps / CPU seconds of learn() (the "
            "process's own time: wall rates on this shared machine swing with other load); medians."
        ),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "train_steps_per_cpu_s": median,
        "train_steps_per_cpu_s_rounds": rates,
        "train_steps_per_wall_s": {k: float(np.median(v)) for k, v in wall_rates.items()},
        "train_steps_per_wall_s_rounds": wall_rates,
        "ratios": ratios,
        "targets": {"kit_ppo_mujoco / sb3_ppo_gymnasium_hopper_v5": 0.9},
    }
