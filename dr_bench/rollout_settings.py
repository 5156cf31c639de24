"""The settings of running a policy outside training, as pure data: what ``dr-bench collect`` records
(:func:`dr_bench.rollout.collection.collect`) and what ``dr-bench evaluate`` scores
(:func:`dr_bench.rollout.model_evaluation.evaluate_model`).

Each field is one command-line option (:func:`dr_bench.cli.fields.add_fields`), with its default and help
written here once; a wrong value is refused as the settings are made, naming its field. Light: the parsers
build their options from these before a command runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from backends.registry import BACKENDS
from dr_bench.described import param
from dr_bench.errors import SettingError
from dr_bench.names import BUILTIN_POLICIES, EVAL_EPISODES, MAX_EPISODE_STEPS


def check_sensor_noise(level: float) -> float:
    """``level`` as a float, or ValueError naming why it is no noise level (NaN, negative, >= 1)."""
    level = float(level)
    if not math.isfinite(level) or not 0.0 <= level < 1.0:
        raise ValueError(f"sensor noise must be a fraction of each signal's spread in [0, 1), got {level}")
    return level


def _at_least_one(name: str, value: int) -> None:
    if value < 1:
        raise SettingError(name, f"{name} must be >= 1, got {value}")


@dataclass(frozen=True)
class CollectionSettings:
    """What a collection of transitions runs: which engine, domain and policy, for how many episodes."""

    backend: str = param("mujoco", help="engine to collect on", choices=sorted(BACKENDS))
    domain: str = param("target", help="preset (source, target) or a parameters JSON file")
    policy: str = param("random", help="a saved model (dr-bench, SB3 PPO zip or rl-zoo3 folder), 'random' "
                                       "(uniform actions) or 'smooth' (AR(1) noise)")
    episodes: int = param(10, help="episodes to record")
    seed: int = param(0, help="episode k resets with seed + k")
    stochastic: bool = param(False, help="sample a model policy's actions (default: its mean)")
    max_episode_steps: int = param(MAX_EPISODE_STEPS, help="time limit per episode")
    no_termination: bool = param(False, help="run every episode to the time limit, on after the hopper falls "
                                             "(long recordings; with --gym-env use the env's keyword, e.g. "
                                             "--gym-kwargs '{\"terminate_when_unhealthy\": false}')")
    sensor_noise: float = param(0.0, help="Gaussian noise of this level times each state signal's spread on "
                                          "every recorded state, and the observations made from the noisy "
                                          "states (what the diagnosis suite's noisy cases have; drawn from "
                                          "seed + 1); with --gym-env too")

    def __post_init__(self) -> None:
        _at_least_one("episodes", self.episodes)
        _at_least_one("max_episode_steps", self.max_episode_steps)
        try:
            check_sensor_noise(self.sensor_noise)
        except ValueError as exc:
            raise SettingError("sensor_noise", str(exc)) from None
        if self.stochastic and self.policy in BUILTIN_POLICIES:
            raise SettingError("stochastic", f"stochastic applies to a model policy; {self.policy!r} is random "
                                             f"already")


@dataclass(frozen=True)
class EvaluationSettings:
    """What an evaluation of a saved model runs: deterministic episodes in one engine and domain."""

    backend: str = param("mujoco", help="engine to evaluate on", choices=sorted(BACKENDS))
    domain: str = param("target", help="preset or a parameters JSON file")
    episodes: int = param(EVAL_EPISODES, help="deterministic episodes")
    seed: int = param(0, help="episode k resets with seed + k")
    video_episodes: int = param(1, help="--video: how many episodes, one after the other")

    def __post_init__(self) -> None:
        _at_least_one("episodes", self.episodes)
        _at_least_one("video_episodes", self.video_episodes)


__all__ = ["CollectionSettings", "EvaluationSettings", "check_sensor_noise"]
