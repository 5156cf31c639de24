"""The Hopper env on both engines: Gymnasium's checks, Hopper-v5's rules, domains, determinism."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dr_bench.domain.parameters import SOURCE, TARGET
from dr_bench.envs.hopper import CONTROL_DT, FRAME_SKIP, INIT_QPOS, OBSERVATION_NAMES, HopperEnv


def test_check_env(make_env):
    check_env(make_env().unwrapped, skip_render_check=True)


def test_spaces_shapes_dtypes(make_env):
    env = make_env()
    assert env.observation_space.shape == (11,) and env.observation_space.dtype == np.float64
    assert env.action_space.shape == (3,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, info = env.reset(seed=1)
    assert obs.shape == (11,) and obs.dtype == np.float64
    assert len(OBSERVATION_NAMES) == 11
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (11,) and isinstance(reward, float)
    assert env.unwrapped.dt == CONTROL_DT == pytest.approx(0.008)  # the asset's 0.002 s times FRAME_SKIP
    assert env.unwrapped.task.frame_skip == FRAME_SKIP == 4
    assert env.spec.max_episode_steps == 1000


def test_observation_is_qpos_tail_and_clipped_qvel(make_env):
    env = make_env()
    env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([1.0, -1.0, 1.0], dtype=np.float32))
    qpos, qvel = env.unwrapped.state()
    np.testing.assert_array_equal(obs, np.concatenate([qpos[1:], np.clip(qvel, -10, 10)]))


def test_reward_terms_in_info(make_env):
    env = make_env()
    env.reset(seed=0)
    action = np.array([0.5, -0.2, 0.1], dtype=np.float32)
    _, reward, _, _, info = env.step(action)
    assert info["reward_survive"] == 1.0
    assert info["reward_ctrl"] == pytest.approx(-1e-3 * float(np.sum(action.astype(float) ** 2)))
    assert info["reward_forward"] == pytest.approx(info["x_velocity"])
    assert reward == pytest.approx(info["reward_forward"] + info["reward_survive"] + info["reward_ctrl"])


def test_domain_by_name_and_override(make_env):
    assert make_env(domain="source").unwrapped.domain == SOURCE
    assert make_env().unwrapped.domain == TARGET
    env = make_env(domain={"torso_mass": 3.0})
    assert env.unwrapped.domain.torso_mass == 3.0
    assert env.unwrapped.sim.get_parameters().body_masses["torso"] == pytest.approx(3.0)


def test_set_domain_takes_effect_at_reset(make_env):
    env = make_env()
    env.reset(seed=0)
    env.unwrapped.set_domain({"torso_mass": 6.0})
    assert env.unwrapped.domain.torso_mass == TARGET.torso_mass  # not yet
    assert env.unwrapped.sim.get_parameters().body_masses["torso"] == pytest.approx(TARGET.torso_mass)
    env.reset(seed=0)
    assert env.unwrapped.domain.torso_mass == 6.0
    assert env.unwrapped.sim.get_parameters().body_masses["torso"] == pytest.approx(6.0)


def _rollout(env: gym.Env, seed: int, steps: int = 60) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        out.append(np.append(obs, reward))
        if terminated:
            break
    return np.concatenate(out)


def test_heavier_torso_changes_motion(make_env):
    light = _rollout(make_env(domain="source"), seed=3)
    heavy = _rollout(make_env(domain="target"), seed=3)
    assert light.shape != heavy.shape or np.abs(light - heavy).max() > 1e-3


def test_same_seed_same_rollout(make_env):
    env = make_env()
    first = _rollout(env, seed=7)
    _rollout(env, seed=8)  # something else in between
    again = _rollout(env, seed=7)
    other_env = _rollout(make_env(), seed=7)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, other_env)
    assert not np.array_equal(first[:11], _rollout(env, seed=9)[:11])


def test_reset_noise_bounds(make_env):
    env = make_env(reset_noise_scale=0.005)
    for seed in range(20):
        env.reset(seed=seed)
        qpos, qvel = env.unwrapped.state()
        assert np.all(np.abs(qpos - INIT_QPOS) <= 0.005 + 1e-12)
        assert np.all(np.abs(qvel) <= 0.005 + 1e-12)
    quiet = make_env(reset_noise_scale=0.0)
    quiet.reset(seed=0)
    np.testing.assert_allclose(quiet.unwrapped.state()[0], INIT_QPOS, atol=1e-12)


@pytest.mark.parametrize(
    "qpos, healthy",
    [
        ([0, 1.25, 0.0, 0, 0, 0], True),
        ([0, 0.70, 0.0, 0, 0, 0], False),  # z must be strictly above 0.7
        ([0, 0.71, 0.0, 0, 0, 0], True),
        ([0, 1.25, 0.2, 0, 0, 0], False),  # torso angle strictly inside (-0.2, 0.2)
        ([0, 1.25, -0.19, 0, 0, 0], True),
        ([500.0, 1.25, 0.0, 0, 0, 0], True),  # rootx is not checked
    ],
)
def test_health_rule(backend, qpos, healthy):
    env = HopperEnv(backend=backend)
    env.sim.set_state(np.array(qpos, dtype=float), np.zeros(6))
    env._qpos, env._qvel = env.sim.get_state()
    assert env.is_healthy is healthy
    env._qvel = np.array([0, 0, 0, 100.0, 0, 0])  # a joint velocity at the state bound
    assert not env.is_healthy
    env.close()


def test_termination_and_truncation(make_env):
    env = make_env()
    env.reset(seed=0)
    steps, terminated = 0, False
    while not terminated and steps < 200:
        _, _, terminated, truncated, info = env.step(np.array([-1.0, 1.0, -1.0], dtype=np.float32))
        steps += 1
    assert terminated and not truncated and steps < 50 and info["reward_survive"] == 0.0
    # Never terminating, the TimeLimit from registration truncates at 1000 steps.
    env = make_env(terminate_when_unhealthy=False)
    env.reset(seed=0)
    for step in range(1, 1001):
        _, _, terminated, truncated, _ = env.step(np.zeros(3, dtype=np.float32))
        assert not terminated
        if truncated:
            break
    assert step == 1000 and truncated


def test_wrong_action_shape_is_refused(make_env):
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action shape \(2,\) does not match the action space \(3,\)"):
        env.unwrapped.step(np.zeros(2))


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="unknown backend 'havok'; valid backends: mujoco, pybullet"):
        gym.make("dr_bench/Hopper-v0", backend="havok")


def test_bad_domain_is_refused(backend):
    with pytest.raises(ValueError, match="torso_mass must be a positive mass"):
        gym.make("dr_bench/Hopper-v0", backend=backend, domain={"torso_mass": -2.0})
