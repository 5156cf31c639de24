"""The fields of one training run (:class:`dr_bench.training.RunSpec`), as pure data: each field's type,
default and help.

``RunSpec`` is this class with its checks and behaviour added. The fields live here, apart from training
(which loads torch and the engines), so that ``dr-bench train`` builds an option from each field before a
command runs, and a grid's or a tuning's shared run fields (:mod:`dr_bench.experiment_fields`) take theirs
from the same definitions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from backends.registry import BACKENDS
from dr_bench.described import param
from dr_bench.names import ALGORITHMS, EVAL_EPISODES, EVAL_EVERY_EPISODES


@dataclass(frozen=True)
class RunSpecFields:
    """Everything that defines a training run (and so whether a folder can be resumed)."""

    algo: str = param(help="the learner", choices=ALGORITHMS)
    backend: str = param("mujoco", help="engine to train and evaluate on", choices=sorted(BACKENDS))
    train_domain: str | dict[str, float] = param(
        "source", help="preset (source, target) or a parameters JSON file")
    eval_domain: str | dict[str, float] = param("target", help="preset or a parameters JSON file")
    timesteps: int | None = param(None, help="budget: total env steps", one_of="budget")
    episodes: int | None = param(None, help="budget: total training episodes", one_of="budget")
    seed: int = param(0, help="seed of the agent, the training episodes and the evaluations")
    eval_every: int = param(EVAL_EVERY_EPISODES, help="training episodes between evaluations (the seed report's K)")
    # Points evenly spread in steps, so the last 20 % of training holds a fixed number of them.
    eval_every_timesteps: int | None = param(
        None, help="evaluate at the first episode end past every this many env steps instead of every K episodes")
    eval_episodes: int = param(EVAL_EPISODES, help="deterministic episodes per evaluation (the seed report's E)")
    final_episodes: int | None = param(None, help="episodes of the last curve point, after training (default: E)")
    # Overrides as spec.json records them (the run's identity); RunSpec.settings is the typed config they give,
    # with n_envs and the PPO preset resolved by the algorithm (dr_bench.agents).
    config: dict[str, Any] = param(help="algorithm hyperparameter overrides", default_factory=dict)
    backend_options: dict[str, Any] = param(help="the engine's own settings", default_factory=dict)
    # A dr_bench.domain.randomization description (e.g. udr(0.5).describe()); evaluation never randomizes.
    randomizer: dict[str, Any] | None = param(
        None, help="domain randomization of the training episodes (default: every one in the train domain)")


__all__ = ["RunSpecFields"]
