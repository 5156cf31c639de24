"""PPO settings SB3 would assert on (a traceback) or train silently with are refused up front, naming the key."""

from __future__ import annotations

import pytest

from dr_bench.agents.ppo import PPOAgent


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
    for preset in ("zoo", "many-env"):
        assert PPOAgent.env_count({"preset": preset}) >= 1
