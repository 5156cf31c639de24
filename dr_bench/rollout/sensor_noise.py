"""Sensor noise on recorded transitions: what a real robot's encoders would add to the states the
simulator (or a Gymnasium env) recorded exactly. The diagnosis suite makes its noisy cases with it, and
``dr-bench collect --sensor-noise`` writes files with it, so a diagnosis can be tried on noisy data
made outside the suite."""

from __future__ import annotations

import numpy as np

from dr_bench.envs.hopper import state_to_observation
from dr_bench.rollout_settings import check_sensor_noise
from dr_bench.transitions.npz import Transitions


def add_sensor_noise(real: Transitions, level: float, rng: np.random.Generator) -> Transitions:
    """Gaussian noise of ``level`` times each state signal's spread on every recorded state, one draw
    per state (row t's next state is row t+1's state, as a sensor would give it); the observations are
    recomputed from the noisy states (keeping any observation noise the env added). ValueError for a bad
    level or a file without the state."""
    level = check_sensor_noise(level)
    if level == 0:
        return real
    if not real.has_state:
        raise ValueError("sensor noise is added to the recorded states, and these transitions have none "
                         "(observations only)")
    qpos, qvel = real.qpos.copy(), real.qvel.copy()
    next_qpos, next_qvel = real.next_qpos.copy(), real.next_qvel.copy()
    std_q = np.vstack([real.qpos, real.next_qpos]).std(axis=0) * level
    std_v = np.vstack([real.qvel, real.next_qvel]).std(axis=0) * level
    env_obs_noise = real.observations - state_to_observation(real.qpos, real.qvel)
    env_next_noise = real.next_observations - state_to_observation(real.next_qpos, real.next_qvel)
    for a, b in real.episode_bounds():
        eq = rng.normal(size=(b - a + 1, qpos.shape[1])) * std_q
        ev = rng.normal(size=(b - a + 1, qvel.shape[1])) * std_v
        qpos[a:b] += eq[:-1]
        next_qpos[a:b] += eq[1:]
        qvel[a:b] += ev[:-1]
        next_qvel[a:b] += ev[1:]
    obs = state_to_observation(qpos, qvel) + env_obs_noise
    next_obs = state_to_observation(next_qpos, next_qvel) + env_next_noise
    return Transitions(obs, real.actions, next_obs, real.rewards, real.terminals, real.timeouts, qpos, qvel,
                       next_qpos, next_qvel, {**real.meta, "sensor_noise": level})
