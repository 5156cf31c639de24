"""The fields of the experiments' settings, as pure data: each field's type, default and help.

:class:`dr_bench.experiments.grid.Grid`, :class:`~dr_bench.experiments.grid.DroidSetup` and
:class:`dr_bench.experiments.tune_spec.TuneSpec` are these classes with their checks and behaviour added. The
fields live here, apart from the experiments (which load torch, the engines and SciPy), so that the command
line builds an option from each field, with its default and help, before a command runs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from dr_bench.calibration_settings import CalibrationSettings
from dr_bench.described import param, same_as
from dr_bench.names import PRIMARY_SCORE, SCENARIO_NAMES, SCORES
from dr_bench.run_fields import RunSpecFields

CONFIGS = ("lower", "upper", "udr", "droid")
#: every configuration a grid may name: CONFIGS (the default grid), UDR with the torso randomized too, the seed
#: report's own DROID procedure and the diagnosis' fix, alone or randomized over its intervals
ALL_CONFIGS = (*CONFIGS, "udr-torso", "droid-rollout", "diagnosed", "diagnosed-dr")
#: DROID's calibration settings unless told, written into every grid's settings: calibrate()'s learning rate (the
#: seed report's rates barely move the torso on the kit's standardized distance: results/tune_droid_1m)
DEFAULT_CALIBRATION_SETTINGS: dict[str, Any] = {"lr": CalibrationSettings.lr}
#: the seeds a tuning trains on unless told: none of them is among a benchmark's (0, 1, 2, ...)
TUNE_SEEDS = (100, 101, 102)
#: how a tuning picks the best setting from its seeds' final returns: the lower end of the 95 % t-interval
#: of the mean (a setting must be good on every seed, not on one lucky one), the interquartile mean, or
#: the plain mean
SELECTIONS = ("lcb", "iqm", "mean")
SEARCHES = ("grid", "optuna")


@dataclass(frozen=True)
class DroidSetupFields:
    """How DROID's parameters are obtained for the ``droid`` configurations (per engine)."""

    # "droid": the report's Algorithm 3; "replay" resets to each real state, "rollout" is the report's way
    method: str = param("droid", help="DROID's calibration method: droid or cmaes")
    mode: str = param("replay", help="replay or rollout")
    policy: str = param("smooth", help="policy collecting the target data: random, smooth, MODEL")
    episodes: int = param(100, help="episodes of target-domain data")  # smooth policy: about 1,800 transitions
    seed: int = param(0, help="seed of the collection and of the calibration")
    settings: dict[str, Any] = param(
        help=f"calibration settings (iterations, step, lr, transitions, ...; default lr={CalibrationSettings.lr})",
        default_factory=lambda: dict(DEFAULT_CALIBRATION_SETTINGS))


# the experiments' classes turn a mapping given for ``calibration`` (here: none, the defaults) into a DroidSetup
@dataclass(frozen=True)
class RunFields:
    """What every run of a benchmark grid or a tuning shares: its budget, its evaluations, the scenario, the
    algorithms' overrides and how DROID's masses are identified."""

    timesteps: int | None = same_as(RunSpecFields, "timesteps")
    episodes: int | None = same_as(RunSpecFields, "episodes")
    eval_every: int = same_as(RunSpecFields, "eval_every")
    eval_every_timesteps: int | None = same_as(RunSpecFields, "eval_every_timesteps")
    eval_episodes: int = same_as(RunSpecFields, "eval_episodes")
    final_episodes: int | None = same_as(RunSpecFields, "final_episodes")
    scenario: str = param("seed", choices=SCENARIO_NAMES,
                          help="the simulator (source) and the real system (target): seed (the seed report's) or multi")
    algo_config: dict[str, dict[str, Any]] = param(help="per algorithm: hyperparameter overrides",
                                                   default_factory=dict)
    calibration: DroidSetupFields | Mapping[str, Any] = param(
        help="how DROID's masses are identified (in a tuning: for each eta searched)", default_factory=dict)


@dataclass(frozen=True)
class GridFields(RunFields):
    """A benchmark grid. Lists name what to run; the other fields define every run."""

    configs: tuple[str, ...] = param(CONFIGS, help=f"comma-separated, of {', '.join(ALL_CONFIGS)}")
    backends: tuple[str, ...] = param(("mujoco", "pybullet"), help="comma-separated engines")
    algos: tuple[str, ...] = param(("ppo",), help="comma-separated, of reinforce, a2c, ppo")
    seeds: tuple[int, ...] = param((0, 1, 2), help="comma-separated training seeds")
    phi: float = param(0.5, help="UDR's spread, in (0, 1)")
    # 2 covers the truth in every case of results/multi_scenario_diagnosis (the largest need there: 1.33)
    dr_widen: float = param(2.0, help="diagnosed-dr: factor on each side of a fitted value's 95 % interval")
    droid_udr: bool = param(False, help="droid: also randomize (UDR with phi) around DROID's masses")
    cross_episodes: int | None = param(None, help="episodes on the other engine's target (default: E)")


@dataclass(frozen=True)
class TuneSpecFields(RunFields):
    """A tuning: what is searched, on which seeds and budget, and how the best setting is chosen."""

    algos: tuple[str, ...] = param(("a2c",), help="comma-separated; each gets its own grid "
                                                   "(dr_bench.experiments.tune_spec.TUNE_GRIDS)")
    stages: tuple[dict[str, tuple[Any, ...]], ...] | None = param(
        None, help="stages to search (parameter -> values) instead of TUNE_GRIDS[algo] per algorithm")
    methods: tuple[str, ...] = param((), help="also search UDR's phi and/or DROID's eta: udr, droid, udr,droid")
    search: str = param("grid", help="grid (staged) or optuna", choices=SEARCHES)
    trials: int = param(20, help="optuna: trials per algorithm")
    backend: str = param("mujoco", help="the engine tuned on")
    seeds: tuple[int, ...] = param(TUNE_SEEDS, help="comma-separated training seeds of every setting (keep them "
                                                    "apart from the benchmark's, which reports its own)")
    train_domain: str = param("source", help="the domain trained in (source and target: the scenario's)")
    eval_domain: str | None = param(None, help="default: target when phi or eta is searched, else source")
    select: str = param("lcb", choices=SELECTIONS,
                        help="how the best setting is chosen from its seeds' returns: lcb (lower end of the 95 % "
                             "t-interval), iqm (interquartile mean) or mean")
    run_score: str = param(PRIMARY_SCORE, choices=SCORES,
                           help="a run's score: late (mean of the evaluations in the last 20 % of training) or final")


__all__ = ["ALL_CONFIGS", "CONFIGS", "DEFAULT_CALIBRATION_SETTINGS", "SEARCHES", "SELECTIONS", "TUNE_SEEDS",
           "DroidSetupFields", "GridFields", "RunFields", "TuneSpecFields", "param"]
