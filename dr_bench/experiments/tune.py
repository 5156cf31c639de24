"""Hyperparameter tuning: the seed report's grids (staged), or an Optuna search over them.

Each algorithm's grid is searched stage by stage (each stage's best setting kept for the next), or
sampled by Optuna's TPE; every setting trains on every seed, and the best setting per algorithm is the
one with the highest selection score of its seeds' run scores (:meth:`TuneSpec.score`; a run's score is
the primary ``late`` score of :mod:`dr_bench.experiments.scores` unless ``run_score`` says otherwise).
Tuning seeds default to 100-102, which no benchmark reports (benchmarks default to 0, 1, 2, ...), so a
benchmark's figures are held out from the choice of its settings. One results folder holds everything;
re-running the same tuning resumes it::

    tune.json               the tuning, its settings, every trial row, the best row per algorithm
    tune.csv, tune.md       the trials and the best settings as tables
    calibration/<engine>_eta<η>.json   DROID's parameters per learning rate η searched
    runs/<algo>/<setting>_s<seed>/     one training run (dr_bench.training)
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats
from tqdm import tqdm

from dr_bench.agents import agent_class
from dr_bench.domain.parameters import resolve_domain
from dr_bench.domain.randomization import udr
from dr_bench.domain.scenarios import get_scenario
from dr_bench.experiment_fields import SEARCHES, SELECTIONS, TUNE_SEEDS, TuneSpecFields
from dr_bench.experiments.executors import Executor, make_executor
from dr_bench.experiments.grid import (
    DroidSetup,
    algorithms,
    check_algo_config,
    check_budget,
    check_folder,
    check_names,
    check_positive_int,
    check_seeds,
    engines,
)
from dr_bench.experiments.scores import SCORES, run_score
from dr_bench.experiments.tables import interval, write_tune_tables
from dr_bench.experiments.tasks import CALIBRATION_TASK, RUN_TASK
from dr_bench.io import atomic_write_json, locked_folder
from dr_bench.provenance import PROVENANCE_KEY, provenance
from dr_bench.learning_curve import read_curve
from dr_bench.training import RunSpec, default_threads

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
TUNE_FILE = "tune.json"


@dataclass(frozen=True)
class TuneSpec(TuneSpecFields):
    """A tuning (its fields: :class:`~dr_bench.experiment_fields.TuneSpecFields`)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "algos", check_names("algorithm", self.algos, algorithms()))
        check_names("backend", [self.backend], engines())
        if self.methods:
            object.__setattr__(self, "methods", check_names("method grid", self.methods, tuple(METHOD_GRIDS)))
        if self.search not in SEARCHES:
            raise ValueError(f"unknown search {self.search!r}; valid: {', '.join(SEARCHES)}")
        if self.select not in SELECTIONS:
            raise ValueError(f"unknown selection {self.select!r}; valid: {', '.join(SELECTIONS)}")
        check_positive_int("final_episodes", self.final_episodes, allow_none=True)
        check_algo_config(self.algo_config)
        check_positive_int("trials", self.trials)
        object.__setattr__(self, "seeds", check_seeds(self.seeds, unique=False))
        check_budget(self.timesteps, self.episodes)
        check_positive_int("eval_every", self.eval_every)
        check_positive_int("eval_episodes", self.eval_episodes)
        check_positive_int("eval_every_timesteps", self.eval_every_timesteps, allow_none=True)
        if self.run_score not in SCORES:
            raise ValueError(f"unknown run_score {self.run_score!r}; valid: {', '.join(SCORES)}")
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
    agent_class(algo)._coerce_config(config)  # unknown hyperparameter names: a clear error now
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


def _slug(setting: Mapping[str, Any]) -> str:
    """A setting's folder name: readable, and unique by the hash of its JSON."""
    text = json.dumps(setting, sort_keys=True)
    readable = re.sub(r"[^A-Za-z0-9.=-]+", "_", ",".join(f"{k}={v}" for k, v in sorted(setting.items())))[:60]
    return f"{readable}_{hashlib.sha1(text.encode()).hexdigest()[:8]}"


@dataclass
class TuneReport:
    out: Path
    trials: list[dict[str, Any]] = field(default_factory=list)  # one row per setting evaluated
    best: dict[str, dict[str, Any]] = field(default_factory=dict)  # algo -> best row
    failed: dict[str, str] = field(default_factory=dict)
    ran: int = 0
    files: dict[str, Path] = field(default_factory=dict)


def run_tune(
    tune: TuneSpec,
    out: str | Path,
    executor: str = "local",
    workers: int = 2,
    ray_address: str | None = None, ray_insecure: bool = False,
    progress: bool = True,
    echo: Callable[[str], None] | None = None,
    threads: int | None = None,
) -> TuneReport:
    """Search each algorithm's grid (staged) or run an Optuna study over it; best setting per algorithm.

    The score of a setting is :meth:`TuneSpec.score` of its seeds' final evaluation returns on the eval
    domain (by default the lower end of the 95 % t-interval of their mean). ``threads``: cores each
    many-env run may use (None: the machine's cores shared among the ``workers``).
    """
    out = Path(out)
    settings = tune.settings()
    check_folder(out, "tuning", settings, TUNE_FILE)
    with locked_folder(out):  # a second driver on this folder is refused, naming this one
        if tune.search == "optuna":
            try:
                import optuna  # noqa: F401
            except ImportError:
                raise ValueError("search optuna needs Optuna: pip install 'dr-bench[tune]'") from None
        report = TuneReport(out)
        executor_obj = make_executor(executor, workers, ray_address, ray_insecure)
        out.mkdir(parents=True, exist_ok=True)
        bar = tqdm(total=0, unit="run", disable=not progress, desc=f"tune ({executor_obj.describe()})")
        write = echo or (bar.write if progress else (lambda s: None))

        def save() -> None:
            atomic_write_json(out / TUNE_FILE, {"tune": {**settings, "algos": list(tune.algos), "search": tune.search,
                                                         "seeds": list(tune.seeds)}, PROVENANCE_KEY: provenance(),
                                                "settings": settings, "best": report.best, "trials": report.trials,
                                                "failed": report.failed})

        save()
        try:
            with executor_obj as ex:
                runner = _TuneRunner(tune, out, ex, report, bar, write, save, threads or default_threads(workers))
                for algo in tune.algos:
                    if tune.search == "grid":
                        runner.grid_search(algo)
                    else:
                        runner.optuna_search(algo, batch=max(1, workers // len(tune.seeds)))
                    scored = [r for r in report.trials if r["algo"] == algo and r["complete"]]
                    if scored:
                        report.best[algo] = max(scored, key=tune.score)
                    save()
        finally:
            bar.close()
        report.files = write_tune_tables(out, report.trials, report.best, tune)
        save()
        return report


class _TuneRunner:
    """Runs settings (all seeds each) on one executor; DROID calibrations per η are cached in the folder."""

    def __init__(self, tune: TuneSpec, out: Path, executor: Executor, report: TuneReport, bar: Any,
                 write: Callable[[str], None], save: Callable[[], None], threads: int) -> None:
        self.tune, self.out, self.ex, self.report, self.bar, self.write = tune, out, executor, report, bar, write
        self.save, self.threads = save, threads

    def grid_search(self, algo: str) -> None:
        """Stage after stage, each setting of a stage on top of the best of the stages before."""
        stages = self.tune.stages_for(algo)
        best: dict[str, Any] = {}
        for index, stage in enumerate(stages):
            names = list(stage)
            candidates = [{**best, **dict(zip(names, combo))} for combo in itertools.product(*(stage[n] for n in names))]
            rows = self.evaluate(algo, index, candidates)
            self.report.trials += rows
            scored = [r for r in rows if r["complete"]]
            if scored:
                winner = max(scored, key=self.tune.score)
                best = dict(winner["setting"])
                self.write(f"{algo} stage {index + 1}/{len(stages)} ({', '.join(names)}): best {best} "
                           f"-> {winner['mean']:.1f}")
            self.save()

    def optuna_search(self, algo: str, batch: int) -> None:
        """TPE (seed 0) over every stage's values at once, ``batch`` trials at a time; a trial's value is its mean."""
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        space: dict[str, list[Any]] = {}
        for stage in self.tune.stages_for(algo):
            for name, values in stage.items():
                space[name] = list(values)
        study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=0))
        done = 0
        while done < self.tune.trials:
            trials = [study.ask() for _ in range(min(batch, self.tune.trials - done))]
            settings = [{name: trial.suggest_categorical(name, values) for name, values in space.items()}
                        for trial in trials]
            rows = self.evaluate(algo, done, settings)
            for trial, row in zip(trials, rows):
                row["trial"] = trial.number
                if row["complete"]:
                    study.tell(trial, row["mean"])
                else:
                    study.tell(trial, state=optuna.trial.TrialState.FAIL)
            self.report.trials += rows
            done += len(trials)
            self.save()

    def score_of(self, folder: Path, metrics: Mapping[str, Any]) -> float:
        """A finished trial run's score (its curve is read only for runs whose metrics predate the late score)."""
        curve = read_curve(folder / "curve.csv") if (folder / "curve.csv").is_file() else None
        return run_score(metrics["spec"], metrics, curve, self.tune.run_score)

    def calibration_path(self, eta: float) -> Path:
        return self.out / "calibration" / f"{self.tune.backend}_eta{eta:g}.json"

    def calibrate(self, etas: Iterable[float]) -> dict[float, dict[str, Any]]:
        """DROID's domain per η (from the folder's cache, else calibrated now); a failed one is left out."""
        domains: dict[float, dict[str, Any]] = {}
        for eta in sorted(set(etas)):
            path = self.calibration_path(eta)
            if path.is_file():
                domains[eta] = json.loads(path.read_text())["domain"]
                continue
            c = asdict(self.tune.calibration)
            c["settings"] = {**c["settings"], "lr": float(eta)}
            self.ex.submit(eta, CALIBRATION_TASK, {"backend": self.tune.backend, "path": str(path.resolve()),
                                                   "calibration": c, "target": self.tune.domain("target"),
                                                   "start": self.tune.domain(self.tune.train_domain)})
        for eta, outcome in self.ex.results():
            if outcome.ok:
                domains[eta] = outcome.value["domain"]
            else:
                self.report.failed[f"calibration eta={eta:g}"] = outcome.error
                self.write(f"calibration with eta={eta:g} failed: {outcome.error}")
        return domains

    def evaluate(self, algo: str, stage: int, settings: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
        """Train every setting on every seed; rows with the score (mean final eval over seeds)."""
        domains = self.calibrate([s["eta"] for s in settings if "eta" in s])
        scores: dict[int, dict[int, float]] = {i: {} for i in range(len(settings))}
        errors: dict[int, str] = {}
        for i, setting in enumerate(settings):
            if "eta" in setting and setting["eta"] not in domains:
                errors[i] = "DROID calibration failed"
                continue
            for seed in self.tune.seeds:
                spec = trial_spec(self.tune, algo, setting, seed, domains.get(setting.get("eta")))
                folder = self.out / "runs" / algo / f"{_slug(setting)}_s{seed}"
                if (folder / "metrics.json").is_file():
                    metrics = json.loads((folder / "metrics.json").read_text())
                    if metrics.get("spec") == spec.as_dict():
                        scores[i][seed] = self.score_of(folder, metrics)
                        continue
                self.ex.submit((i, seed), RUN_TASK, {"spec": spec.as_dict(), "folder": str(folder.resolve()),
                                                     "cross_backends": [], "cross_episodes": 1,
                                                     "threads": self.threads})
                self.bar.total = (self.bar.total or 0) + 1
                self.bar.refresh()
        for (i, seed), outcome in self.ex.results():
            self.bar.update(1)
            if outcome.ok:
                self.report.ran += 1
                folder = self.out / "runs" / algo / f"{_slug(settings[i])}_s{seed}"
                scores[i][seed] = self.score_of(folder, outcome.value["metrics"])
            else:
                errors[i] = outcome.error
                self.report.failed[f"{algo} {json.dumps(settings[i], sort_keys=True)} seed {seed}"] = outcome.error
                self.write(f"{algo} {settings[i]} seed {seed} failed: {outcome.error}")
        return [self._row(algo, stage, setting, scores[i], errors.get(i)) for i, setting in enumerate(settings)]

    def _row(self, algo: str, stage: int, setting: Mapping[str, Any], scores: Mapping[int, float],
             error: str | None) -> dict[str, Any]:
        """A trial row: the setting, its seeds' final returns and their interval; complete if every seed ran."""
        values = [scores[s] for s in self.tune.seeds if s in scores]
        complete = len(values) == len(self.tune.seeds) and error is None
        summary = interval(values) if values else {"n": 0, "mean": float("nan"), "std": float("nan"),
                                                   "ci_low": float("nan"), "ci_high": float("nan")}
        return {"algo": algo, "stage": stage, "setting": dict(setting), "complete": complete, "per_seed": values,
                **summary, "error": error or ""}


__all__ = ["METHOD_GRIDS", "SELECTIONS", "TUNE_GRIDS", "TUNE_SEEDS", "TuneReport", "TuneSpec", "run_tune", "trial_spec"]
