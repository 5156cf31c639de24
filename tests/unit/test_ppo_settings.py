"""PPO settings SB3 would assert on (a traceback) or train silently with are refused up front, naming the key."""

from __future__ import annotations

import pytest

from dr_bench.agents import with_env_count
from dr_bench.agents.a2c import A2CConfig
from dr_bench.agents.ppo import PPOAgent
from dr_bench.agents.ppo_settings import PRESETS, PPOConfig, process_zoo_hyperparams
from dr_bench.agents.sb3_files import ZooLinearSchedule
from dr_bench.training import RunSpec


@pytest.mark.parametrize("key, value, wanted", [
    ("n_steps", -1, "positive integer"), ("n_steps", 2.5, "an integer"), ("batch_size", 1, ">= 2"),
    ("n_epochs", 0, "positive integer"), ("gamma", 1.5, r"in \(0, 1\]"), ("gae_lambda", -0.1, r"in \[0, 1\]"),
    ("clip_range", 0.0, "positive"), ("ent_coef", -1e-3, "non-negative"), ("max_grad_norm", float("nan"), "finite"),
    ("clip_range", "lin_-0.2", "positive"),
])
def test_out_of_range_ppo_values_are_refused(key, value, wanted):
    with pytest.raises(ValueError, match=f"ppo hyperparameter {key} .*{wanted}"):
        PPOAgent.config_from({key: value})


def test_one_step_per_rollout_is_refused():
    with pytest.raises(ValueError, match="n_steps \\* n_envs must be at least 2"):
        PPOAgent.config_from({"n_steps": 1})


def test_the_presets_pass_the_checks():
    for preset in PRESETS:
        assert PPOAgent.env_count({"preset": preset}) >= 1


def test_a_learning_rate_schedule_is_the_zoos_linear_one():
    config = PPOAgent.config_from({"learning_rate": "lin_5e-4", "preset": "many-env"})
    setup = process_zoo_hyperparams(config.entry())
    schedule = setup.ppo_kwargs["learning_rate"]
    assert isinstance(schedule, ZooLinearSchedule)
    assert schedule(1.0) == pytest.approx(5e-4) and schedule(0.5) == pytest.approx(2.5e-4)  # SB3's progress_remaining


@pytest.mark.parametrize("value, wanted", [("lin_-1", "positive"), ("exp_3", "unsupported schedule"),
                                           ("lin_x", "unsupported schedule"), (True, "wrong type")])
def test_a_bad_learning_rate_schedule_is_refused(value, wanted):
    with pytest.raises(ValueError, match=wanted):
        PPOAgent.config_from({"learning_rate": value})


#: every preset's entry as the kit's ppo.yml gave it when the presets were named; a results folder records the
#: preset's name only, so a name must keep meaning these hyperparameters
_POLICY_KWARGS = "dict( log_std_init=-1, net_arch=dict(pi=[256, 256], vf=[256, 256]), optimizer_kwargs=dict(fused=True) )"
_MANY_ENV = {"normalize": True, "n_envs": 32, "policy": "MlpPolicy", "n_timesteps": 1000000.0, "batch_size": 256,
             "n_steps": 64, "gamma": 0.99, "learning_rate": 0.0005, "ent_coef": 0.0, "clip_range": 0.2, "n_epochs": 10,
             "gae_lambda": 0.95, "policy_kwargs": _POLICY_KWARGS}
FROZEN_PRESETS = {
    "zoo": {"normalize": True, "n_envs": 1, "policy": "MlpPolicy", "n_timesteps": 1000000.0, "batch_size": 32,
            "n_steps": 512, "gamma": 0.999, "learning_rate": 9.80828e-05, "ent_coef": 0.00229519, "clip_range": 0.2,
            "n_epochs": 5, "gae_lambda": 0.99, "max_grad_norm": 0.7, "vf_coef": 0.835671,
            "policy_kwargs": "dict( log_std_init=-2, ortho_init=False, activation_fn=nn.ReLU, "
                             "net_arch=dict(pi=[256, 256], vf=[256, 256]) )"},
    "many-env": _MANY_ENV,
    "many-env-lin": {**_MANY_ENV, "learning_rate": "lin_5e-4"},
    "many-env-lin-64": {**_MANY_ENV, "n_envs": 64, "n_steps": 32, "n_epochs": 8, "learning_rate": "lin_5e-4"},
}


def test_every_preset_name_keeps_its_hyperparameters():
    assert sorted(PRESETS) == sorted(FROZEN_PRESETS)
    for preset, frozen in FROZEN_PRESETS.items():
        assert PPOAgent.hyperparameters({"preset": preset}) == frozen, preset


def test_a_run_spec_holds_its_algorithm_config_typed_and_records_only_the_overrides():
    overrides = with_env_count("ppo", {}, n_envs=32)
    spec = RunSpec(algo="ppo", timesteps=1000, config=overrides)
    assert isinstance(spec.settings, PPOConfig)
    assert (spec.settings.preset, spec.settings.n_envs, spec.n_envs) == ("many-env-lin", 32, 32)
    assert spec.as_dict()["config"] == {"preset": "many-env-lin", "n_envs": 32}  # spec.json: the run's identity
    assert RunSpec(algo="ppo", timesteps=1000).n_envs == 1  # rl-zoo3's one-env entry
    a2c = RunSpec(algo="a2c", episodes=2, config={"gamma": 0.9})
    assert isinstance(a2c.settings, A2CConfig) and a2c.settings.gamma == 0.9 and a2c.n_envs == 1
    with pytest.raises(ValueError, match="unknown a2c config key"):
        RunSpec(algo="a2c", episodes=2, config={"gamma_typo": 0.9})
