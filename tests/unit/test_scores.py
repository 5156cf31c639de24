"""A run's primary score (the mean of its late evaluations), the evaluation schedule in steps, and the
benchmark's record of which tuning chose its settings."""

import json
import math

import pytest

from dr_bench.agents import Budget, TrainingProgress
from dr_bench.experiments.benchmark_report import tuning_lines
from dr_bench.experiments.scores import run_score
from dr_bench.experiments.tune_spec import TuneSpec, trial_spec
from dr_bench.learning_curve import late_eval_mean, late_window
from dr_bench.training import RunSpec


def _rows(points):
    return [{"episodes": i, "timesteps": t, "wall_seconds": 0.0, "eval_mean": r, "eval_std": 0.0}
            for i, (t, r) in enumerate(points)]


def test_late_score_is_the_mean_of_the_evaluations_in_the_last_fifth():
    rows = _rows([(0, 5.0), (500, 100.0), (790, 1e6), (800, 10.0), (900, 20.0), (1000, 60.0)])
    assert late_eval_mean(rows, Budget(timesteps=1000)) == (pytest.approx(30.0), 3)
    assert [r["timesteps"] for r in late_window(rows, Budget(timesteps=1000), share=0.5)] == [500, 790, 800, 900, 1000]
    by_episodes = late_eval_mean(rows, Budget(episodes=5))  # the budget's own unit: episodes 4 and 5
    assert by_episodes == (pytest.approx(40.0), 2)
    assert math.isnan(late_eval_mean(rows[:2], Budget(timesteps=1000))[0])


def test_run_score_reads_metrics_or_the_curve_alike():
    rows = _rows([(0, 0.0), (800, 10.0), (1000, 30.0)])
    spec = {"timesteps": 1000, "episodes": None}
    assert run_score(spec, {"final_eval_mean": 30.0}, rows, "late") == pytest.approx(20.0)
    assert run_score(spec, {"final_eval_mean": 30.0, "late_eval_mean": 20.0}, None, "late") == 20.0
    assert run_score(spec, {"final_eval_mean": 30.0}, rows, "final") == 30.0
    with pytest.raises(ValueError, match="unknown score"):
        run_score(spec, {}, rows, "best")


def test_evaluation_schedule_in_steps_follows_crossings_not_episodes():
    spec = RunSpec(algo="reinforce", episodes=10, eval_every_timesteps=100)
    last = {"timesteps": 180.0}
    assert not spec.evaluation_due(TrainingProgress(7, 199, 0.0, 1), last)
    assert spec.evaluation_due(TrainingProgress(3, 201, 0.0, 1), last)  # 200 crossed, whatever the episode count
    assert "eval_every_timesteps" not in RunSpec(algo="reinforce", episodes=10).as_dict()  # old specs unchanged
    with pytest.raises(ValueError, match="eval_every_timesteps must be a positive integer"):
        RunSpec(algo="reinforce", episodes=10, eval_every_timesteps=0)


def test_tuning_a_scheduled_rate_tunes_its_initial_value():
    tune = TuneSpec(algos=("ppo",), timesteps=1000, algo_config={"ppo": {"preset": "many-env-lin", "n_envs": 2}})
    spec = trial_spec(tune, "ppo", {"learning_rate": 2.5e-4}, 100, None)
    assert spec.config["learning_rate"] == "lin_0.00025"
    constant = TuneSpec(algos=("ppo",), timesteps=1000, algo_config={"ppo": {"preset": "many-env", "n_envs": 2}})
    assert trial_spec(constant, "ppo", {"learning_rate": 2.5e-4}, 100, None).config["learning_rate"] == 2.5e-4
    assert tune.seeds == (100, 101, 102)  # apart from a benchmark's 0, 1, 2, ...


def test_summary_says_whether_the_benchmark_seeds_were_held_out():
    tuning = [{"folder": "t", "backend": "mujoco", "seeds": [100, 101], "best": {"ppo": {"setting": {"phi": 0.5}}}}]
    assert "held out" in tuning_lines(tuning, [0, 1, 2])[0]
    assert "not held out" in tuning_lines([{**tuning[0], "seeds": [1, 100]}], [0, 1, 2])[0]
    assert "no tuning is recorded" in tuning_lines([], [0])[0]
    json.dumps(tuning)
