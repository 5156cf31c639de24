"""A tuning's settings: the grids searched (the seed report's, and the sim-to-real methods'), the
:class:`TuneSpec` that checks and scores them, and the run of one setting on one seed (:func:`trial_spec`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats

from dr_bench.agents import agent_class
from dr_bench.domain.parameters import resolve_domain
from dr_bench.domain.randomization import udr
from dr_bench.domain.scenarios import get_scenario
from dr_bench.errors import SettingError
from dr_bench.experiment_fields import SEARCHES, SELECTIONS, TUNE_SEEDS, TuneSpecFields
from dr_bench.experiments.grid import (
    DroidSetup, algorithms, check_algo_config, check_budget, check_names, check_positive_int, check_seeds, engines,
)
from dr_bench.experiments.scores import SCORES
from dr_bench.training import RunSpec

#: The seed report's hyperparameter grids (its Tables II-VI; the value it chose first), as stages searched
#: one after another, each stage's best kept for the next: one table per stage.
TUNE_GRIDS: dict[str, list[dict[str, list[Any]]]] = {
    "reinforce": [{"learning_rate": [1e-3, 7.5e-4, 5e-4, 2.5e-4, 1e-4]}, {"gamma": [0.99, 0.97]},
                  {"hidden_size": [64, 128, 256]}],
    "a2c": [{"learning_rate": [1e-3, 7.5e-4, 5e-4, 2.5e-4, 1e-4]}, {"gamma": [0.99, 0.97]},
            {"hidden_size": [64, 128, 256]}, {"batch_size": [32, 8, 16, 64]},
            {"critic_coef": [0.5, 0.25, 0.75]}, {"entropy_coef": [0.25, 0.0, 0.5, 0.75]}],
    "ppo": [{"learning_rate": [2.5e-4, 1e-3, 7.5e-4, 5e-4, 1e-4]}],
}
#: grids of the sim-to-real methods: UDR's spread φ (the seed report's) and DROID's learning rate η. The seed
#: report's η grid (1e-4 ... 5e-3) is in the units of its own distance: on the kit's standardized distance
#: such rates leave the torso at the source's mass after 15 iterations (results/tune_droid_1m/), so η is searched
#: on a log scale around the rate that moves it (0.5 parameter units per unit of distance gradient).
METHOD_GRIDS: dict[str, dict[str, list[Any]]] = {"udr": {"phi": [0.5, 0.25, 0.75]},
                                                 "droid": {"eta": [0.5, 0.125, 0.25, 1.0]}}
METHOD_KEYS = ("phi", "eta")


@dataclass(frozen=True)
class TuneSpec(TuneSpecFields):
    """A tuning (its fields: :class:`~dr_bench.experiment_fields.TuneSpecFields`)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "algos", check_names("algorithm", self.algos, algorithms()))
        check_names("backend", [self.backend], engines())
        if self.methods:
            object.__setattr__(self, "methods", check_names("method grid", self.methods, tuple(METHOD_GRIDS)))
        if self.search not in SEARCHES:
            raise SettingError("search", f"unknown search {self.search!r}; valid: {', '.join(SEARCHES)}")
        if self.select not in SELECTIONS:
            raise SettingError("select", f"unknown selection {self.select!r}; valid: {', '.join(SELECTIONS)}")
        check_positive_int("final_episodes", self.final_episodes, allow_none=True)
        check_algo_config(self.algo_config)
        check_positive_int("trials", self.trials)
        object.__setattr__(self, "seeds", check_seeds(self.seeds, unique=False))
        check_budget(self.timesteps, self.episodes)
        check_positive_int("eval_every", self.eval_every)
        check_positive_int("eval_episodes", self.eval_episodes)
        check_positive_int("eval_every_timesteps", self.eval_every_timesteps, allow_none=True)
        if self.run_score not in SCORES:
            raise SettingError("run_score", f"unknown run_score {self.run_score!r}; valid: {', '.join(SCORES)}")
        get_scenario(self.scenario)
        resolve_domain(self.train_domain)
        if self.eval_domain is not None:
            resolve_domain(self.eval_domain)
        if isinstance(self.calibration, Mapping):
            object.__setattr__(self, "calibration", DroidSetup(**self.calibration))
        if self.stages is not None:
            object.__setattr__(self, "stages", _checked_stages(self.stages))
        for algo in self.algos:
            for stage in self.stages_for(algo):
                for value in stage.get("phi", ()):
                    udr(value)  # phi in (0, 1)
                for value in stage.get("eta", ()):
                    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                        raise ValueError(f"DROID's eta must be a positive number, got {value!r}")
                trial_spec(self, algo, {k: v[0] for k, v in stage.items()}, self.seeds[0], None)  # validates names

    def stages_for(self, algo: str) -> list[dict[str, tuple[Any, ...]]]:
        stages = list(self.stages) if self.stages is not None else [
            {k: tuple(v) for k, v in s.items()} for s in TUNE_GRIDS.get(algo, [])]
        stages += [{k: tuple(v) for k, v in METHOD_GRIDS[m].items()} for m in self.methods]
        return stages

    def eval_domain_for(self, algo: str) -> str:
        if self.eval_domain is not None:
            return self.eval_domain
        searched = {k for s in self.stages_for(algo) for k in s}
        return "target" if searched & set(METHOD_KEYS) else "source"

    def settings(self) -> dict[str, Any]:
        return json.loads(json.dumps({
            "backend": self.backend, "timesteps": self.timesteps, "episodes": self.episodes,
            "eval_every": self.eval_every, "eval_episodes": self.eval_episodes, "train_domain": self.train_domain,
            "eval_domain": self.eval_domain, "calibration": asdict(self.calibration),
            **({"algo_config": self.algo_config} if self.algo_config else {}),
            **({"select": self.select} if self.select != "lcb" else {}),
            **({"final_episodes": self.final_episodes} if self.final_episodes is not None else {}),
            **({"eval_every_timesteps": self.eval_every_timesteps} if self.eval_every_timesteps is not None else {}),
            **({"scenario": self.scenario} if self.scenario != "seed" else {}),
            "run_score": self.run_score}))

    def domain(self, name: str) -> str | dict[str, Any]:
        """A domain by name: ``source`` and ``target`` are the scenario's simulator and real system."""
        scenario = get_scenario(self.scenario)
        chosen = {"source": scenario.source, "target": scenario.target}.get(name, name)
        return chosen if isinstance(chosen, str) else dict(chosen)

    def score(self, row: Mapping[str, Any]) -> float:
        """The selection score of a trial row (higher is better)."""
        values = np.asarray(row["per_seed"], dtype=float)
        if self.select == "mean":
            return float(values.mean())
        if self.select == "iqm":
            return float(stats.trim_mean(values, 0.25))
        return float(row["ci_low"]) if len(values) > 1 else float(values.mean())


def _checked_stages(stages: Iterable[Mapping[str, Iterable[Any]]]) -> tuple[dict[str, tuple[Any, ...]], ...]:
    checked = []
    for stage in stages:
        if not stage:
            raise ValueError("a tuning stage needs at least one parameter")
        values_of = {}
        for name, values in stage.items():
            values = tuple(values)
            if not values:
                raise ValueError(f"tuning parameter {name} needs at least one value")
            values_of[name] = values
        checked.append(values_of)
    return tuple(checked)


def _algo_config(algo: str, setting: Mapping[str, Any], base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A trial's hyperparameters (PPO: zoo keys become overrides) on top of the tuning's fixed ones. A PPO
    learning rate searched on a preset whose rate follows a schedule (``lin_5e-4``) is that schedule's initial
    rate (``lin_<value>``): the search changes the rate, not the schedule."""
    hyper = {k: v for k, v in setting.items() if k not in METHOD_KEYS}
    config: dict[str, Any] = dict(base or {})
    if algo != "ppo":
        return {**config, **hyper}
    if "learning_rate" in hyper:
        rate = hyper.pop("learning_rate")
        preset_rate = agent_class(algo).hyperparameters(config).get("learning_rate")
        scheduled = isinstance(preset_rate, str) and preset_rate.startswith("lin_") and not isinstance(rate, str)
        config["learning_rate"] = f"lin_{rate:g}" if scheduled else rate
    if hyper:  # other zoo keys: gamma, batch_size, n_steps, ent_coef, ...
        config["overrides"] = {**dict(config.get("overrides") or {}), **hyper}
    return config


def trial_spec(tune: TuneSpec, algo: str, setting: Mapping[str, Any], seed: int,
               droid_domain: Mapping[str, Any] | None) -> RunSpec:
    """The run of one setting on one seed (``eta``: trained in DROID's domain for that η)."""
    config = _algo_config(algo, setting, tune.algo_config.get(algo))
    train_domain: str | dict[str, Any] = tune.domain(tune.train_domain)
    if "eta" in setting:
        train_domain = dict(droid_domain) if droid_domain is not None else (
            {"preset": train_domain} if isinstance(train_domain, str) else train_domain)
    randomizer = udr(setting["phi"], base=train_domain).describe() if "phi" in setting else None
    return RunSpec(algo=algo, backend=tune.backend, train_domain=train_domain,
                   eval_domain=tune.domain(tune.eval_domain_for(algo)),
                   timesteps=tune.timesteps, episodes=tune.episodes, seed=seed, eval_every=tune.eval_every,
                   eval_every_timesteps=tune.eval_every_timesteps, eval_episodes=tune.eval_episodes, config=config,
                   randomizer=randomizer, final_episodes=tune.final_episodes)


__all__ = ["METHOD_GRIDS", "SELECTIONS", "TUNE_GRIDS", "TUNE_SEEDS", "TuneSpec", "trial_spec"]
