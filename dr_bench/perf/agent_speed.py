"""Training speed of the agents, side by side (``dr-bench perf agents``).

PPO with the kit's MuJoCo env against plain Stable-Baselines3 PPO on Gymnasium's ``Hopper-v5`` with the same
rl-zoo3 hyperparameters (and VecNormalize), and the kit's REINFORCE and A2C against SB3's A2C (rl-zoo3's Hopper-v4
A2C entry: SB3 defaults with VecNormalize) on the same env. The ratios use each process's CPU time: on a shared
machine the wall rate swings with other load, and these one-env agents use one thread, so CPU time is what the
agent itself costs.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from dr_bench import HOPPER_ENV_ID
from dr_bench.agents import Budget, make_agent
from dr_bench.agents.ppo_settings import process_zoo_hyperparams, zoo_hyperparams
from dr_bench.perf.timer import Stopwatch, interleaved_rounds, machine, medians, ratio_table, split_rates

RATIOS = {
    "kit_ppo_mujoco / sb3_ppo_gymnasium_hopper_v5": ("kit_ppo_mujoco", "sb3_ppo_gymnasium_hopper_v5"),
    "kit_ppo_pybullet / sb3_ppo_gymnasium_hopper_v5": ("kit_ppo_pybullet", "sb3_ppo_gymnasium_hopper_v5"),
    "kit_a2c_mujoco / sb3_a2c_kit_mujoco": ("kit_a2c_mujoco", "sb3_a2c_kit_mujoco"),
    "kit_reinforce_mujoco / sb3_a2c_kit_mujoco": ("kit_reinforce_mujoco", "sb3_a2c_kit_mujoco"),
    "sb3_a2c_kit_mujoco / sb3_a2c_gymnasium_hopper_v5": ("sb3_a2c_kit_mujoco", "sb3_a2c_gymnasium_hopper_v5"),
}


def sb3_rate(algo: str, env_id: str, env_kwargs: dict[str, Any], timesteps: int, seed: int) -> dict[str, float]:
    """Training steps/s (wall, cpu) of plain SB3 (zoo hyperparameters, VecNormalize) on a Gymnasium env id."""
    venv = DummyVecEnv([lambda: Monitor(gym.make(env_id, **env_kwargs))])
    if algo == "ppo":
        setup = process_zoo_hyperparams(zoo_hyperparams("Hopper-v4"))
        venv = VecNormalize(venv, **(setup.normalize_kwargs or {}))
        model = PPO(env=venv, seed=seed, verbose=0, device="cpu", **setup.ppo_kwargs)
    else:
        venv = VecNormalize(venv, gamma=0.99)  # rl-zoo3 a2c.yml Hopper-v4: normalize, SB3 defaults
        model = A2C("MlpPolicy", venv, seed=seed, verbose=0, device="cpu")
    with Stopwatch() as clock:
        model.learn(total_timesteps=timesteps)
    venv.close()
    return {"wall": model.num_timesteps / clock.wall, "cpu": model.num_timesteps / clock.cpu}


def kit_rate(algo: str, backend: str, timesteps: int, seed: int) -> dict[str, float]:
    """Training steps/s (wall, cpu) of a kit agent on the kit's env (source domain)."""
    env = gym.make(HOPPER_ENV_ID, backend=backend, domain="source")
    agent = make_agent(algo, env, None, seed=seed)
    with Stopwatch() as clock:
        agent.learn(Budget(timesteps=timesteps))
    env.close()
    return {"wall": agent.timesteps / clock.wall, "cpu": agent.timesteps / clock.cpu}


def run_agent_benchmark(timesteps: int = 4096, repeats: int = 3, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Training steps per second of each candidate; medians over interleaved rounds and their ratios."""
    if timesteps < 512 or repeats < 1:
        raise ValueError(f"timesteps must be >= 512 (one PPO rollout) and repeats >= 1, got {timesteps}, {repeats}")
    torch.set_num_threads(1)  # the same for every candidate; one core each, as the benchmark grid runs them
    candidates = {
        "sb3_ppo_gymnasium_hopper_v5": lambda: sb3_rate("ppo", "Hopper-v5", {}, timesteps, seed),
        "kit_ppo_mujoco": lambda: kit_rate("ppo", "mujoco", timesteps, seed),
        "kit_ppo_pybullet": lambda: kit_rate("ppo", "pybullet", timesteps, seed),
        "sb3_a2c_gymnasium_hopper_v5": lambda: sb3_rate("a2c", "Hopper-v5", {}, timesteps, seed),
        "sb3_a2c_kit_mujoco": lambda: sb3_rate("a2c", HOPPER_ENV_ID, {"backend": "mujoco"}, timesteps, seed),
        "kit_a2c_mujoco": lambda: kit_rate("a2c", "mujoco", timesteps, seed),
        "kit_reinforce_mujoco": lambda: kit_rate("reinforce", "mujoco", timesteps, seed),
    }
    rates = interleaved_rounds(candidates, repeats, desc="agent benchmark rounds", progress=progress)
    cpu, wall = split_rates(rates, "cpu"), split_rates(rates, "wall")
    median = medians(cpu)
    return {
        "method": (
            f"{repeats} interleaved rounds; each candidate trains a fresh agent for {timesteps} env steps "
            "(seed 0, torch 1 thread, source domain for kit envs); steps / CPU seconds of learn() (the "
            "process's own time: wall rates on this shared machine swing with other load); medians."
        ),
        "machine": machine(),
        "train_steps_per_cpu_s": median,
        "train_steps_per_cpu_s_rounds": cpu,
        "train_steps_per_wall_s": medians(wall),
        "train_steps_per_wall_s_rounds": wall,
        "ratios": ratio_table(median, RATIOS),
        "targets": {"kit_ppo_mujoco / sb3_ppo_gymnasium_hopper_v5": 0.9},
    }
