"""Speed of many envs per call and of the many-env PPO, against Gymnasium's and SB3's own ways.

Env steps per second under uniform random actions (one policy call's worth of actions per step,
autoreset on), for:

- the kit's :class:`~dr_bench.envs.vector.HopperVectorEnv` on MuJoCo and PyBullet (``threads`` cores);
- Gymnasium's ``SyncVectorEnv`` and ``AsyncVectorEnv`` of ``Hopper-v5``, and SB3's ``SubprocVecEnv``;
- the two-core physics limit: the raw ``mj_step`` rate of one core (4 steps per call, random
  controls, reset when fallen) times the cores, divided by the frame skip;
- what the engines reach with no env around them, the ceilings of any env on them: a bare
  ``mujoco.batch.Batch`` of N Hoppers on ``threads`` threads (controls in, ``step``, fallen rows reset),
  and the raw ``stepSimulation`` rate of one core on the kit's PyBullet Hopper (its motors set each
  physics step), times the cores, divided by the frame skip.

PPO training steps per second (``learn`` only, fresh agents) for the kit's many-env preset (the one
``--n-envs N > 1`` selects, :data:`~dr_bench.names.MANY_ENV_DEFAULT`), the faster ``many-env-lin-64``
(64 envs x 32 steps, 8 epochs), today's zoo preset (one env), and plain SB3 PPO on ``Hopper-v5`` with the
many-env preset's hyperparameters (``DummyVecEnv``, VecNormalize, the same torch threads).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import torch
from stable_baselines3 import PPO
from mujoco.batch import Batch
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

from backends import HOPPER_ASSET, backend_class
from dr_bench import HOPPER_ENV_ID
from dr_bench.agents import Budget, make_agent
from dr_bench.agents.ppo_settings import PRESETS, kit_hyperparams, process_zoo_hyperparams
from dr_bench.envs.hopper import FRAME_SKIP
from dr_bench.names import MANY_ENV_DEFAULT
from dr_bench.perf.timer import interleaved_rounds, machine, medians, ratio_table


def _vector_rate(make: Callable[[], Any], n: int, steps: int, seed: int) -> float:
    """Env steps/s of a Gymnasium vector env (autoreset), ``steps`` batched steps of random actions."""
    env = make()
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    env.reset(seed=seed)
    start = time.perf_counter()
    for batch in actions:
        env.step(batch)
    elapsed = time.perf_counter() - start
    env.close()
    return steps * n / elapsed


def _sb3_subproc_rate(n: int, steps: int, seed: int) -> float:
    env = SubprocVecEnv([lambda: gym.make("Hopper-v5") for _ in range(n)])
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    env.seed(seed)
    env.reset()
    start = time.perf_counter()
    for batch in actions:
        env.step(batch)
    elapsed = time.perf_counter() - start
    env.close()
    return steps * n / elapsed


def _raw_mj_step_rate(physics_steps: int, seed: int) -> float:
    """Physics steps/s of bare ``mj_step`` on one core: 4 steps per call, random controls, resets."""
    model = mujoco.MjModel.from_xml_path(str(HOPPER_ASSET))
    data = mujoco.MjData(model)
    data.qpos[1] = 1.25
    controls = np.random.default_rng(seed).uniform(-1, 1, (physics_steps // FRAME_SKIP, 3))
    start = time.perf_counter()
    for ctrl in controls:
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data, nstep=FRAME_SKIP)
        if data.qpos[1] < 0.7:
            mujoco.mj_resetData(model, data)
            data.qpos[1] = 1.25
    return len(controls) * FRAME_SKIP / (time.perf_counter() - start)


def _bare_mujoco_batch_rate(n: int, steps: int, threads: int, seed: int) -> float:
    """Env steps/s of a bare ``mujoco.batch.Batch`` of ``n`` Hoppers: random controls, ``FRAME_SKIP``
    steps per call, rows reset when fallen. No observation, reward or bookkeeping."""
    model = mujoco.MjModel.from_xml_path(str(HOPPER_ASSET))
    batch = Batch(model, n, nthread=min(threads, n))
    qpos, ctrl = batch.bind("qpos"), batch.bind("ctrl")
    fresh = mujoco.MjData(model)
    reset_row = np.empty(batch.state.shape[1])
    mujoco.mj_getState(model, fresh, reset_row, mujoco.mjtState.mjSTATE_INTEGRATION)
    qpos[:, 1] = 1.25
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, n, 3))
    start = time.perf_counter()
    for controls in actions:
        ctrl[:] = controls
        batch.step(nstep=FRAME_SKIP)
        fallen = qpos[:, 1] < 0.7
        if fallen.any():
            batch.state[fallen] = reset_row
            qpos[fallen, 1] = 1.25
    return steps * n / (time.perf_counter() - start)


def _raw_pybullet_step_rate(physics_steps: int, seed: int) -> float:
    """Physics steps/s of bare Bullet steps on one core, the kit's PyBullet Hopper: motor torques set
    before each step (:meth:`~backends.pybullet.PyBulletBackend.step_engine`), random controls, the height
    read after each control step and the start restored when fallen."""
    robot = backend_class("pybullet")(HOPPER_ASSET)
    qpos, qvel = robot.get_state()
    qpos[1] = 1.25
    robot.set_state(qpos, qvel)
    gear = robot.get_parameters().gear
    torques = (np.random.default_rng(seed).uniform(-1, 1, (physics_steps // FRAME_SKIP, 3)) * gear).tolist()
    start = time.perf_counter()
    for torque in torques:
        robot.step_engine(torque, FRAME_SKIP)
        if robot.get_state()[0][1] < 0.7:
            robot.set_state(qpos, qvel)
    elapsed = time.perf_counter() - start
    robot.close()
    return len(torques) * FRAME_SKIP / elapsed


def env_candidates(ns: tuple[int, ...], steps: int, threads: int, seed: int,
                   with_processes: bool = True) -> dict[str, Callable[[], float]]:
    """name -> a measurement returning env steps/s (``steps`` env steps per measurement)."""
    candidates: dict[str, Callable[[], float]] = {
        "mj_step_one_core": lambda: _raw_mj_step_rate(steps * FRAME_SKIP, seed),
        "pybullet_step_one_core": lambda: _raw_pybullet_step_rate(steps * FRAME_SKIP, seed),
    }
    for n in ns:
        batches = max(1, steps // n)
        candidates[f"mujoco_batch_bare_n{n}"] = lambda n=n, k=batches: _bare_mujoco_batch_rate(n, k, threads, seed)
        for backend in ("mujoco", "pybullet"):
            candidates[f"kit_{backend}_n{n}"] = (
                lambda b=backend, n=n, k=batches: _vector_rate(
                    lambda: gym.make_vec(HOPPER_ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                                         backend=b, threads=threads), n, k, seed))
        candidates[f"gymnasium_sync_hopper_v5_n{n}"] = lambda n=n, k=batches: _vector_rate(
            lambda: gym.make_vec("Hopper-v5", num_envs=n, vectorization_mode="sync"), n, k, seed)
        if with_processes:
            candidates[f"gymnasium_async_hopper_v5_n{n}"] = lambda n=n, k=batches: _vector_rate(
                lambda: gym.make_vec("Hopper-v5", num_envs=n, vectorization_mode="async"), n, k, seed)
            candidates[f"sb3_subproc_hopper_v5_n{n}"] = lambda n=n, k=batches: _sb3_subproc_rate(n, k, seed)
    return candidates


def _kit_ppo_rate(preset: str, timesteps: int, threads: int, seed: int) -> float:
    config = {"preset": preset}
    n_envs = process_zoo_hyperparams(kit_hyperparams(PRESETS[preset])).n_envs
    if n_envs > 1:
        env = gym.make_vec(HOPPER_ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point",
                           backend="mujoco", domain="source", threads=threads, autoreset_mode="same_step")
    else:
        env = gym.make(HOPPER_ENV_ID, backend="mujoco", domain="source")
    agent = make_agent("ppo", env, config, seed=seed, threads=threads if n_envs > 1 else 1)
    start = time.perf_counter()
    agent.learn(Budget(timesteps=timesteps))
    elapsed = time.perf_counter() - start
    steps = agent.timesteps
    env.close()
    return steps / elapsed


def _sb3_ppo_rate(timesteps: int, threads: int, seed: int) -> float:
    """Plain SB3 PPO on Hopper-v5 with the many-env preset's hyperparameters, DummyVecEnv of its n_envs."""
    setup = process_zoo_hyperparams(kit_hyperparams(PRESETS[MANY_ENV_DEFAULT]))
    torch.set_num_threads(threads)
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Hopper-v5") for _ in range(setup.n_envs)]),
                        **(setup.normalize_kwargs or {}))
    model = PPO(env=venv, seed=seed, verbose=0, device="cpu", **setup.ppo_kwargs)
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    elapsed = time.perf_counter() - start
    steps = model.num_timesteps
    venv.close()
    return steps / elapsed


def ppo_candidates(timesteps: int, zoo_timesteps: int, threads: int, seed: int) -> dict[str, Callable[[], float]]:
    return {
        "kit_ppo_many_env_mujoco": lambda: _kit_ppo_rate(MANY_ENV_DEFAULT, timesteps, threads, seed),
        "kit_ppo_many_env_lin_64_mujoco": lambda: _kit_ppo_rate("many-env-lin-64", timesteps, threads, seed),
        "kit_ppo_zoo_mujoco": lambda: _kit_ppo_rate("zoo", zoo_timesteps, threads, seed),
        "sb3_ppo_many_env_hopper_v5": lambda: _sb3_ppo_rate(timesteps, threads, seed),
    }


# The PPO training-rate ratios, and the ratios the speed goals are about (their goals).
PPO_PAIRS = {
    "kit_ppo_many_env_mujoco / kit_ppo_zoo_mujoco": ("kit_ppo_many_env_mujoco", "kit_ppo_zoo_mujoco"),
    "kit_ppo_many_env_lin_64_mujoco / kit_ppo_zoo_mujoco": ("kit_ppo_many_env_lin_64_mujoco", "kit_ppo_zoo_mujoco"),
    "kit_ppo_many_env_mujoco / sb3_ppo_many_env_hopper_v5": ("kit_ppo_many_env_mujoco", "sb3_ppo_many_env_hopper_v5"),
}
VECTOR_GOALS = {
    "kit_mujoco_n64 / gymnasium_sync_hopper_v5_n64": 3.0, "kit_mujoco_n64 / physics_limit": 0.8,
    "kit_pybullet_n64 / kit_mujoco_n64": 0.5, "kit_ppo_many_env_mujoco / kit_ppo_zoo_mujoco": 5.0,
    "kit_ppo_many_env_lin_64_mujoco / kit_ppo_zoo_mujoco": 5.0,
}


def _env_pairs(ns: tuple[int, ...]) -> dict[str, tuple[str, str]]:
    """The env-rate ratios. The engines' own ceilings: how far below the limit mujoco.batch itself runs on these
    cores, how much of that the env keeps, and the PyBullet / MuJoCo ratio left with no Python work at all."""
    pairs: dict[str, tuple[str, str]] = {
        "pybullet_physics_limit / physics_limit": ("pybullet_physics_limit", "physics_limit"),
    }
    for n in ns:
        kit = f"kit_mujoco_n{n}"
        pairs[f"mujoco_batch_bare_n{n} / physics_limit"] = (f"mujoco_batch_bare_n{n}", "physics_limit")
        pairs[f"{kit} / mujoco_batch_bare_n{n}"] = (kit, f"mujoco_batch_bare_n{n}")
        pairs[f"{kit} / gymnasium_sync_hopper_v5_n{n}"] = (kit, f"gymnasium_sync_hopper_v5_n{n}")
        pairs[f"{kit} / physics_limit"] = (kit, "physics_limit")
        pairs[f"kit_pybullet_n{n} / {kit}"] = (f"kit_pybullet_n{n}", kit)
        pairs[f"{kit} / gymnasium_async_hopper_v5_n{n}"] = (kit, f"gymnasium_async_hopper_v5_n{n}")
        pairs[f"{kit} / sb3_subproc_hopper_v5_n{n}"] = (kit, f"sb3_subproc_hopper_v5_n{n}")
    return pairs


def _method(rounds: int, env_steps: int, ppo_timesteps: int, zoo_timesteps: int, threads: int, seed: int,
            cores: int) -> str:
    return (f"{rounds} interleaved rounds, medians of wall-clock rates; env candidates take {env_steps} env "
            "steps of uniform random actions (autoreset); PPO candidates train fresh agents (seed "
            f"{seed}) for {ppo_timesteps} steps ({zoo_timesteps} for the one-env zoo preset); kit_ppo_many_env is "
            f"the {MANY_ENV_DEFAULT} preset, kit_ppo_many_env_lin_64 the many-env-lin-64 one; the kit's "
            f"vector env and the many-env PPO use {threads} threads; physics_limit = mj_step_one_core x "
            f"{cores} cores / frame skip {FRAME_SKIP}; pybullet_physics_limit the same of bare stepSimulation on the "
            "kit's PyBullet Hopper; mujoco_batch_bare_nN a bare mujoco.batch.Batch of N Hoppers, no env.")


def run_vector_benchmark(ns: tuple[int, ...] = (16, 64), env_steps: int = 20_000, ppo_timesteps: int = 40_960,
                         zoo_timesteps: int = 10_240, rounds: int = 3, threads: int | None = None, seed: int = 0,
                         progress: bool = True, with_processes: bool = True) -> dict[str, Any]:
    """Env and PPO training rates, interleaved rounds, medians and the ratios the goals are about."""
    threads = threads or os.cpu_count() or 1
    env_rates = interleaved_rounds(env_candidates(ns, env_steps, threads, seed, with_processes), rounds,
                                   desc="vector env rounds", progress=progress)
    ppo_rates = interleaved_rounds(ppo_candidates(ppo_timesteps, zoo_timesteps, threads, seed), rounds,
                                   desc="PPO rounds", progress=progress)
    env_median = medians(env_rates)
    cores = os.cpu_count() or 1
    env_median["physics_limit"] = env_median["mj_step_one_core"] * cores / FRAME_SKIP
    env_median["pybullet_physics_limit"] = env_median["pybullet_step_one_core"] * cores / FRAME_SKIP
    ppo_median = medians(ppo_rates)
    ratios = {**ratio_table(env_median, _env_pairs(ns)), **ratio_table(ppo_median, PPO_PAIRS)}
    targets = {label: goal for label, goal in VECTOR_GOALS.items() if label in ratios}
    return {
        "method": _method(rounds, env_steps, ppo_timesteps, zoo_timesteps, threads, seed, cores),
        "machine": machine(),
        "threads": threads,
        "env_steps_per_s": env_median,
        "env_steps_per_s_rounds": env_rates,
        "train_steps_per_s": ppo_median,
        "train_steps_per_s_rounds": ppo_rates,
        "ratios": ratios,
        "targets": targets,
    }
