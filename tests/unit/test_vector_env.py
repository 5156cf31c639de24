"""The kit's vector env: sub-env i is bit for bit the single env reset with seed s + i, on both engines."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import dr_bench  # noqa: F401  (registers the env)
from conftest import no_gl_for
from dr_bench.agents.vec_env import SB3VecEnv
from dr_bench.envs.vector import HopperVectorEnv

ENV_ID = "dr_bench/Hopper-v0"


def make_vec(backend: str, n: int, **kwargs) -> HopperVectorEnv:
    return gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", backend=backend, **kwargs)


def _compare(backend: str, n: int, steps: int, mode: str, threads: int = 1, **env_kwargs) -> int:
    """Step the vector env and n single envs with the same actions; assert every output is equal.
    Returns how many episodes ended."""
    venv = make_vec(backend, n, autoreset_mode=mode, threads=threads, **env_kwargs)
    singles = [gym.make(ENV_ID, backend=backend, **env_kwargs) for _ in range(n)]
    try:
        obs, info = venv.reset(seed=7)
        for i, env in enumerate(singles):
            single_obs, single_info = env.reset(seed=7 + i)
            np.testing.assert_array_equal(obs[i], single_obs)
            assert info["x_position"][i] == single_info["x_position"]
        rng = np.random.default_rng(3)
        waiting = np.zeros(n, dtype=bool)
        ended = 0
        for _ in range(steps):
            actions = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
            obs, rewards, terminated, truncated, info = venv.step(actions)
            for i, env in enumerate(singles):
                if waiting[i]:  # next_step mode: this step reset sub-env i and ignored its action
                    single_obs, _ = env.reset()
                    np.testing.assert_array_equal(obs[i], single_obs)
                    assert rewards[i] == 0 and not terminated[i] and not truncated[i]
                    continue
                single_obs, reward, term, trunc, single_info = env.step(actions[i])
                assert (term, trunc) == (terminated[i], truncated[i])
                step_info = info["final_info"] if (mode == "same_step" and (term or trunc)) else info
                for key in ("x_velocity", "reward_forward", "reward_ctrl", "reward_survive"):
                    assert step_info[key][i] == single_info[key], key
                assert rewards[i] == reward
                if mode == "same_step" and (term or trunc):
                    np.testing.assert_array_equal(info["final_obs"][i], single_obs)
                    single_obs, _ = env.reset()
                    ended += 1
                elif term or trunc:
                    ended += 1
                np.testing.assert_array_equal(obs[i], single_obs)
            waiting = (terminated | truncated) if mode == "next_step" else waiting
        return ended
    finally:
        venv.close()
        for env in singles:
            env.close()


@pytest.mark.parametrize("n", [1, 16])
def test_sub_env_i_is_the_single_env_seeded_s_plus_i(backend, n):
    ended = _compare(backend, n, 150, "same_step", threads=2, domain={"torso_mass": 3.0})
    assert ended > 0  # random actions end episodes: autoresets were exercised


def test_next_step_autoreset_is_the_single_env_too(backend):
    assert _compare(backend, 3, 120, "next_step") > 0
    assert _compare(backend, 3, 120, "next_step", effects=["action_delay=1", "observation_noise=0.02"]) > 0


def test_a_restarting_step_leaves_the_callers_actions_as_they_were(backend):
    venv = make_vec(backend, 4)  # next_step: rows that ended get zero controls on the step that restarts them
    venv.reset(seed=0)
    actions = np.ones((4, 3))  # float64: np.asarray inside step does not copy it
    restarted = False
    for _ in range(200):
        waiting = venv._needs_reset.copy()
        venv.step(actions)
        restarted |= bool(waiting.any())
        np.testing.assert_array_equal(actions, np.ones((4, 3)))
    venv.close()
    assert restarted


def test_delay_noise_effects_and_truncation_match_the_single_env(backend):
    _compare(backend, 4, 90, "same_step", threads=2, domain="source", max_episode_steps=25,
             effects=["action_delay=2", "observation_noise=0.02", "joint_damping=2.0"])


def test_truncation_at_the_registered_1000_steps(backend):
    venv = make_vec(backend, 2, autoreset_mode="disabled", terminate_when_unhealthy=False)
    assert venv.max_episode_steps == 1000
    venv.reset(seed=0)
    for t in range(1000):
        _, _, terminated, truncated, _ = venv.step(np.zeros((2, 3)))
        assert not terminated.any()
        assert truncated.all() == (t == 999)
    with pytest.raises(ValueError, match="reset them"):
        venv.step(np.zeros((2, 3)))
    venv.reset(options={"reset_mask": np.array([True, True])})
    venv.close()


def test_set_domain_acts_per_env_at_its_next_reset(backend):
    venv = make_vec(backend, 3, domain="source")
    venv.reset(seed=0)
    venv.set_domain({"torso_mass": 5.0}, envs=[1])
    assert venv.domains[1].torso_mass == pytest.approx(2.53429174)  # not before the reset
    venv.reset()
    assert [d.torso_mass for d in venv.domains] == pytest.approx([2.53429174, 5.0, 2.53429174])
    single = gym.make(ENV_ID, backend=backend, domain={"preset": "source", "torso_mass": 5.0})
    obs, _ = venv.reset(seed=4)
    single_obs, _ = single.reset(seed=5)
    actions = np.tile([0.3, -0.2, 0.5], (3, 1))
    for _ in range(20):  # until the single env ends its episode (the vector env would reset there)
        obs, *_ = venv.step(actions)
        single_obs, _, terminated, truncated, _ = single.step(actions[1])
        np.testing.assert_array_equal(obs[1], single_obs)
        if terminated or truncated:
            break
    venv.close()
    single.close()


def test_domain_sampler_gives_every_reset_its_own_draw(backend):
    draws = iter(np.linspace(2.0, 6.0, 40))
    venv = make_vec(backend, 4, domain_sampler=lambda: {"torso_mass": float(next(draws))})
    venv.reset(seed=0)
    assert [d.torso_mass for d in venv.domains] == pytest.approx(list(np.linspace(2.0, 6.0, 40)[:4]))
    venv.close()


def test_sb3_adapter_gives_terminal_observation_and_time_limit(backend):
    venv = SB3VecEnv(make_vec(backend, 2, autoreset_mode="same_step", max_episode_steps=5,
                              terminate_when_unhealthy=False))
    venv.seed(11)
    venv.reset()
    for _ in range(4):
        _, rewards, dones, infos = venv.step(np.zeros((2, 3)))
        assert rewards.dtype == np.float32 and not dones.any()
    obs, _, dones, infos = venv.step(np.zeros((2, 3)))
    assert dones.all()
    for i in range(2):
        assert infos[i]["TimeLimit.truncated"] is True
        assert infos[i]["terminal_observation"].shape == (11,)
        assert not np.array_equal(infos[i]["terminal_observation"], obs[i])  # obs is the new episode's
        assert "reward_forward" in infos[i]
    venv.close()


def test_sb3_adapter_env_method_reaches_only_the_sub_envs_named(backend):
    venv = SB3VecEnv(make_vec(backend, 3, domain="source", autoreset_mode="same_step"))
    assert venv.env_method("set_domain", {"torso_mass": 5.0}, indices=[2]) == [None]
    venv.reset()
    assert [d.torso_mass for d in venv.get_attr("domains")[0]] == pytest.approx([2.53429174, 2.53429174, 5.0])
    assert venv.env_method("set_domain", "target") == [None, None, None]  # every sub-env, one call
    venv.reset()
    assert [d.torso_mass for d in venv.env.domains] == pytest.approx([3.53429174] * 3)
    with pytest.raises(ValueError, match="cannot be called on sub-envs \\[1\\] alone"):
        venv.env_method("state", indices=[1])  # a method of the whole vector: not for one sub-env
    venv.close()


def test_sb3_evaluate_policy_scores_the_adapters_episodes_without_a_warning(backend, recwarn):
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    venv = SB3VecEnv(make_vec(backend, 2, autoreset_mode="same_step", max_episode_steps=7,
                              terminate_when_unhealthy=False))
    assert venv.env_is_wrapped(Monitor) == [True, True] and venv.env_is_wrapped(gym.wrappers.TimeLimit, 1) == [False]
    venv.seed(0)
    venv.reset()
    returns = np.zeros(2)
    for _ in range(7):
        _, rewards, dones, infos = venv.step(np.zeros((2, 3)))
        returns += rewards
    assert dones.all() and [info["episode"]["l"] for info in infos] == [7, 7]
    assert [info["episode"]["r"] for info in infos] == pytest.approx(returns, abs=1e-5)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=8, seed=0)
    rewards, lengths = evaluate_policy(model, venv, n_eval_episodes=2, return_episode_rewards=True)
    assert lengths == [7, 7] and not [w for w in recwarn if "Monitor" in str(w.message)]
    venv.close()


def test_sb3_adapter_images_come_from_the_vector_env(backend):
    from gymnasium.vector import SyncVectorEnv

    if no_gl_for(backend):
        pytest.skip("MuJoCo draws with EGL or OSMesa, and neither library is installed")

    envs = SyncVectorEnv([lambda: gym.make(ENV_ID, backend=backend, render_mode="rgb_array", width=32, height=24)] * 2,
                         autoreset_mode=AutoresetMode.SAME_STEP)
    venv = SB3VecEnv(envs)
    venv.reset()
    images = venv.get_images()
    assert len(images) == 2 and all(image.shape == (24, 32, 3) and image.dtype == np.uint8 for image in images)
    venv.close()
    plain = SB3VecEnv(make_vec(backend, 2, autoreset_mode="same_step"))
    with pytest.warns(UserWarning, match="rgb_array"):
        assert plain.get_images() == [None, None]  # made without render_mode, the vector env draws nothing
    plain.close()


def test_sb3_adapter_needs_same_step_autoreset(backend):
    env = make_vec(backend, 1)
    with pytest.raises(ValueError, match="same_step"):
        SB3VecEnv(env)
    env.close()


@pytest.mark.parametrize("kwargs, message", [
    ({"num_envs": 0}, "num_envs must be a positive integer"),
    ({"num_envs": 2, "threads": 0}, "threads must be a positive integer"),
    ({"num_envs": 2, "autoreset_mode": "sometimes"}, "unknown autoreset_mode"),
    ({"num_envs": 2, "domain": "nowhere"}, "unknown domain"),
])
def test_bad_vector_env_arguments_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        HopperVectorEnv(**kwargs)


def test_autoreset_mode_is_in_the_metadata():
    env = make_vec("mujoco", 2, autoreset_mode="same_step")
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    env.close()


def test_an_unknown_task_setting_is_refused_by_name():
    with pytest.raises(TypeError, match="unknown task settings frame_skp"):
        HopperVectorEnv(num_envs=1, frame_skp=2)
    env = HopperVectorEnv(num_envs=1, frame_skip=2, reset_noise_scale=0.0)
    assert env.task.frame_skip == 2 and env.task.reset_noise_scale == 0.0
    env.close()
