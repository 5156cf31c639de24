"""Many-env PPO: training runs in the vector env, budgets, checkpoints and resume, threads, the CLI's checks."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import dr_bench  # noqa: F401  (registers the env)
from dr_bench.agents import Budget, load_agent, make_agent
from dr_bench.agents.ppo import PPOAgent
from dr_bench.agents.ppo_settings import PRESETS, kit_hyperparams, process_zoo_hyperparams, zoo_hyperparams
from dr_bench.cli.common import many_env_config
from dr_bench.domain.randomization import DomainSampler, udr
from dr_bench.names import MANY_ENV_DEFAULT
from dr_bench.training import RunSpec, train

TINY = {"preset": "many-env", "n_envs": 4, "n_steps": 16, "batch_size": 32, "n_epochs": 1}


def _venv(backend: str, n: int, **kwargs):
    return gym.make_vec("dr_bench/Hopper-v0", num_envs=n, vectorization_mode="vector_entry_point", backend=backend,
                        autoreset_mode="same_step", **kwargs)


def test_zoo_preset_is_rl_zoo3s_own_hopper_entry():
    assert kit_hyperparams("dr_bench/Hopper-v0") == zoo_hyperparams("Hopper-v4")


def test_many_env_preset_asks_for_many_envs():
    assert process_zoo_hyperparams(kit_hyperparams("dr_bench/Hopper-v0-many-env")).n_envs > 1
    assert PPOAgent.env_count({"preset": "many-env"}) > 1
    assert PPOAgent.env_count({}) == 1


def test_ppo_trains_in_a_vector_env_and_resumes(backend, tmp_path):
    env = _venv(backend, 4, threads=2)
    agent = make_agent("ppo", env, TINY, seed=0, threads=2)
    agent.learn(Budget(timesteps=128))
    assert agent.timesteps == 128 and agent.episodes > 0
    agent.save(tmp_path / "m.zip")
    again = load_agent(tmp_path / "m.zip", env=env)
    again.learn(Budget(timesteps=256))
    assert again.timesteps == 256
    env.close()


def test_an_episode_budget_counts_episodes_of_every_env():
    env = _venv("mujoco", 4)
    agent = make_agent("ppo", env, TINY, seed=0)
    agent.learn(Budget(episodes=10))
    assert agent.episodes >= 10  # stops at the rollout boundary after the 10th finished episode
    env.close()


def test_a_vector_env_of_the_wrong_size_is_refused():
    env = _venv("mujoco", 3)
    with pytest.raises(ValueError, match="n_envs=4 but the env given has 3"):
        make_agent("ppo", env, TINY)
    env.close()


@pytest.mark.parametrize("algo", ["reinforce", "a2c"])
def test_one_env_agents_refuse_a_vector_env(algo):
    env = _venv("mujoco", 2)
    with pytest.raises(ValueError, match="trains in one env"):
        make_agent(algo, env)
    env.close()


def test_many_env_run_records_what_it_used_and_resumes(tmp_path):
    spec = RunSpec(algo="ppo", backend="mujoco", train_domain="source", timesteps=256, eval_every=5, eval_episodes=2,
                   final_episodes=3, config=TINY, randomizer=udr(0.5).describe())
    metrics = train(spec, tmp_path / "run", progress=False, threads=2)
    assert metrics["n_envs"] == 4 and metrics["threads"] == 2 and metrics["timesteps"] == 256
    assert metrics["hyperparameters"]["learning_rate"] == 5e-4  # the preset's value, resolved
    assert metrics["hyperparameters"]["n_steps"] == 16 and metrics["hyperparameters"]["n_envs"] == 4
    assert metrics["provenance"]["packages"]["mujoco"]
    stored = json.loads((tmp_path / "run" / "spec.json").read_text())
    assert "provenance" in stored
    assert train(spec, tmp_path / "run", progress=False)["timesteps"] == 256  # complete: reported, not rerun
    progress = json.loads((tmp_path / "run" / "progress.json").read_text())
    assert progress["randomizer_state"]["draws"] >= 4  # every sub-env drew its own domain


def test_a_many_env_model_evaluates_in_one_env(tmp_path):
    env = _venv("mujoco", 4)
    agent = make_agent("ppo", env, TINY, seed=0)
    agent.learn(Budget(timesteps=64))
    agent.save(tmp_path / "m.zip")
    env.close()
    single = gym.make("dr_bench/Hopper-v0")
    loaded = load_agent(tmp_path / "m.zip", env=single)
    obs, _ = single.reset(seed=0)
    np.testing.assert_array_equal(loaded.act(obs), agent.act(obs))
    single.close()


def test_domain_sampler_state_round_trip():
    sampler = DomainSampler(udr(0.5).describe(), seed=3)
    sampler()
    state = sampler.state()
    after = [sampler().foot_mass for _ in range(3)]
    again = DomainSampler(udr(0.5).describe(), seed=99)
    again.restore(state)
    assert [again().foot_mass for _ in range(3)] == after


def test_many_envs_without_a_preset_get_the_linear_learning_rate_decay():
    config = many_env_config("ppo", {}, 4, None)
    assert config == {"preset": MANY_ENV_DEFAULT, "n_envs": 4}
    entry = PPOAgent.config_from(config).entry()
    assert entry["learning_rate"] == "lin_5e-4" and entry["n_envs"] == 4
    # the default is the constant-rate entry otherwise unchanged
    assert {k: v for k, v in entry.items() if k not in ("learning_rate", "n_envs")} == \
        {k: v for k, v in kit_hyperparams(PRESETS["many-env"]).items() if k not in ("learning_rate", "n_envs")}
    assert many_env_config("ppo", {}, 4, "many-env")["preset"] == "many-env"


def test_the_fast_preset_takes_the_same_samples_per_update_from_half_the_policy_calls():
    fast = kit_hyperparams(PRESETS["many-env-lin-64"])
    lin = kit_hyperparams(PRESETS["many-env-lin"])
    assert fast["n_envs"] == 2 * lin["n_envs"] and fast["n_envs"] * fast["n_steps"] == lin["n_envs"] * lin["n_steps"]
    assert fast["n_epochs"] == 8 and lin["n_epochs"] == 10
    changed = ("n_envs", "n_steps", "n_epochs")
    assert {k: v for k, v in fast.items() if k not in changed} == {k: v for k, v in lin.items() if k not in changed}
    assert many_env_config("ppo", {}, None, "many-env-lin-64") == {"preset": "many-env-lin-64"}


def _cli(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dr_bench.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("args, message", [
    (["--algo", "reinforce", "--n-envs", "4"], "--n-envs 4 needs an algorithm that trains in many envs at once: ppo"),
    (["--algo", "ppo", "--n-envs", "0"], "--n-envs must be >= 1"),
    (["--algo", "ppo", "--threads", "0"], "--threads must be >= 1"),
    (["--algo", "ppo", "--preset", "fast"], "--preset: unknown preset 'fast'; valid: zoo, many-env, many-env-lin, many-env-lin-64"),
    (["--algo", "a2c", "--preset", "many-env"], "--preset is for ppo"),
])
def test_bad_many_env_arguments_get_one_line_and_exit_2(tmp_path, args, message):
    result = _cli("train", *args, "--timesteps", "100", "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()
