"""PPO settings SB3 would assert on (a traceback) or train silently with are refused up front, naming the key."""

from __future__ import annotations

import pytest

from dr_bench.agents.ppo import PRESETS, PPOAgent, ZooLinearSchedule, process_zoo_hyperparams


@pytest.mark.parametrize("key, value, wanted", [
    ("n_steps", -1, "positive integer"), ("n_steps", 2.5, "an integer"), ("batch_size", 1, ">= 2"),
    ("n_epochs", 0, "positive integer"), ("gamma", 1.5, r"in \(0, 1\]"), ("gae_lambda", -0.1, r"in \[0, 1\]"),
    ("clip_range", 0.0, "positive"), ("ent_coef", -1e-3, "non-negative"), ("max_grad_norm", float("nan"), "finite"),
    ("clip_range", "lin_-0.2", "positive"),
])
def test_out_of_range_ppo_values_are_refused(key, value, wanted):
    with pytest.raises(ValueError, match=f"ppo hyperparameter {key} .*{wanted}"):
        PPOAgent._coerce_config({key: value})


def test_one_step_per_rollout_is_refused():
    with pytest.raises(ValueError, match="n_steps \\* n_envs must be at least 2"):
        PPOAgent._coerce_config({"n_steps": 1})


def test_the_presets_pass_the_checks():
    for preset in PRESETS:
        assert PPOAgent.env_count({"preset": preset}) >= 1


def test_a_learning_rate_schedule_is_the_zoos_linear_one():
    config = PPOAgent._coerce_config({"learning_rate": "lin_5e-4", "preset": "many-env"})
    setup = process_zoo_hyperparams(config.entry())
    schedule = setup.ppo_kwargs["learning_rate"]
    assert isinstance(schedule, ZooLinearSchedule)
    assert schedule(1.0) == pytest.approx(5e-4) and schedule(0.5) == pytest.approx(2.5e-4)  # SB3's progress_remaining


@pytest.mark.parametrize("value, wanted", [("lin_-1", "positive"), ("exp_3", "unsupported schedule"),
                                           ("lin_x", "unsupported schedule"), (True, "wrong type")])
def test_a_bad_learning_rate_schedule_is_refused(value, wanted):
    with pytest.raises(ValueError, match=wanted):
        PPOAgent._coerce_config({"learning_rate": value})
