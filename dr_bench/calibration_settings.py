"""How a calibration runs: one settings dataclass for both methods and both modes.

Apart from :mod:`dr_bench.calibration` (which loads the engines), so that ``calibrate``'s options take their
defaults from here before the command runs."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dr_bench.described import param
from dr_bench.names import DROID_RESULTS, MAX_EPISODE_STEPS

AVERAGE_ITERATES = 5  # DROID's "average" and "best" results: the mean of this many last iterates


@dataclass(frozen=True)
class CalibrationSettings:
    """How a calibration runs; fields a method does not use are ignored by it."""

    iterations: int = param(15, help="DROID iterations M / CMA-ES generations (at most)")
    step: float = param(0.05, help="DROID finite-difference probe step, in the parameters' units (kg for masses)")
    lr: float = param(0.5, help="DROID learning rate, parameter units per unit of distance gradient")
    difference: str = param("central", choices=("central", "forward"),
                            help="DROID finite difference: central (2 probes per parameter) or forward (1 probe "
                                 "and the nominal)")
    # "last" is the seed report's Algorithm 3; "average" is Polyak averaging; neither wins at every learning rate
    result: str = param("best", choices=DROID_RESULTS,
                        help=f"DROID's result: best (the lowest distance among the iterates and the mean of the last "
                             f"{AVERAGE_ITERATES}), last (the final iterate) or average (that mean)")
    average_iterates: int = AVERAGE_ITERATES  # DROID with result "average": how many of the last iterates are averaged
    sigma: float = param(0.2, help="CMA-ES initial step, relative to the start values")
    popsize: int | None = param(None, help="CMA-ES candidates per generation (default cma's, 8 for 4 parameters)")
    transitions: int | None = param(None, help="replay: real transitions replayed, a fixed random subset (default all)")
    rollout_episodes: int | None = param(None, help="rollout: simulated episodes per candidate (default the real "
                                                    "file's count)")
    max_episode_steps: int = MAX_EPISODE_STEPS  # rollout: episode cut, as the env's time limit
    stochastic: bool | None = None  # rollout: sample a model policy's actions (None: as the real file's meta says)
    threads: int | None = None  # an engine that takes a thread count (MuJoCo's mujoco.rollout): None, one per CPU, at most 8
    batched: bool = True  # batch the simulations where the engine batches (False: the seam's plain loop, rollout through the env)

    def __post_init__(self) -> None:
        def positive_int(name: str, value: Any, allow_none: bool = False) -> None:
            if value is None and allow_none:
                return
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"calibration setting {name} must be a positive integer, got {value!r}")

        def positive_float(name: str, value: Any) -> None:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"calibration setting {name} must be a positive number, got {value!r}")

        positive_int("iterations", self.iterations)
        positive_float("step", self.step)
        positive_float("lr", self.lr)
        positive_float("sigma", self.sigma)
        if self.difference not in ("central", "forward"):
            raise ValueError(f"calibration setting difference must be 'central' or 'forward', got {self.difference!r}")
        if self.result not in DROID_RESULTS:
            raise ValueError(f"calibration setting result must be one of {', '.join(DROID_RESULTS)}, got {self.result!r}")
        positive_int("average_iterates", self.average_iterates)
        positive_int("popsize", self.popsize, allow_none=True)
        if self.popsize is not None and self.popsize < 2:
            raise ValueError(f"calibration setting popsize must be >= 2, got {self.popsize}")
        positive_int("transitions", self.transitions, allow_none=True)
        if self.transitions is not None and self.transitions < 2:
            raise ValueError(f"calibration setting transitions must be >= 2, got {self.transitions}")
        positive_int("rollout_episodes", self.rollout_episodes, allow_none=True)
        positive_int("max_episode_steps", self.max_episode_steps)
        positive_int("threads", self.threads, allow_none=True)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def of(cls, settings: CalibrationSettings | Mapping[str, Any] | None) -> CalibrationSettings:
        """Settings from themselves, a mapping of their fields (an unknown one is refused) or None (defaults)."""
        if settings is None:
            return cls()
        if isinstance(settings, Mapping):
            valid = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(settings) - valid)
            if unknown:
                raise ValueError(f"unknown calibration setting {unknown[0]!r}; settings: {', '.join(sorted(valid))}")
            return cls(**settings)
        if not isinstance(settings, cls):
            raise ValueError(f"settings must be CalibrationSettings or a mapping, got {type(settings).__name__}")
        return settings
