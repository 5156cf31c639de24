"""A wrong setting names its field as data, and the command line turns the field into its option."""

import pytest

from dr_bench.cli.common import BUDGET_ERROR, flagged
from dr_bench.errors import SettingError
from dr_bench.experiments.grid import Grid
from dr_bench.experiments.tune_spec import TuneSpec
from dr_bench.rollout_settings import CollectionSettings, EvaluationSettings
from dr_bench.seeds import check_seed


@pytest.mark.parametrize("make, field", [
    (lambda: Grid(configs=("lower",), timesteps=10, eval_every=0), "eval_every"),
    (lambda: Grid(configs=("lower",), timesteps=10, dr_widen=-1.0), "dr_widen"),
    (lambda: Grid(configs=("lower",), timesteps=10, seeds=(1, 1)), "seeds"),
    (lambda: Grid(configs=("lower",), timesteps=10, episodes=5), "budget"),
    (lambda: TuneSpec(algos=("ppo",), timesteps=10, search="random"), "search"),
    (lambda: TuneSpec(algos=("ppo",), timesteps=10, run_score="best"), "run_score"),
    (lambda: check_seed(-1, "calibration_seed"), "calibration_seed"),
    (lambda: CollectionSettings(episodes=0), "episodes"),
    (lambda: CollectionSettings(max_episode_steps=0), "max_episode_steps"),
    (lambda: CollectionSettings(sensor_noise=float("nan")), "sensor_noise"),
    (lambda: CollectionSettings(policy="smooth", stochastic=True), "stochastic"),
    (lambda: EvaluationSettings(video_episodes=0), "video_episodes"),
])
def test_each_check_names_the_field_it_refuses(make, field):
    with pytest.raises(SettingError) as caught:
        make()
    assert caught.value.field == field


def test_the_option_takes_the_fields_place_or_goes_before_the_message():
    flags = {"eval_every": "--eval-every", "search": "--search"}
    assert flagged(SettingError("eval_every", "eval_every must be a positive integer, got 0"), flags) == \
        "--eval-every must be a positive integer, got 0"
    assert flagged(SettingError("search", "unknown search 'x'"), flags) == "--search: unknown search 'x'"
    assert flagged(SettingError("budget", "give exactly one budget: timesteps or episodes"), flags) == BUDGET_ERROR
    # not matched by its text: a plain error, or a field the command has no option for, keeps its message
    assert flagged(ValueError("eval_every must be a positive integer"), flags) == "eval_every must be a positive integer"
    assert flagged(SettingError("trials", "trials must be a positive integer"), flags) == "trials must be a positive integer"
