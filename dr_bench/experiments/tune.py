"""Hyperparameter tuning: the seed report's grids (staged), or an Optuna search over them (the grids and the
tuning's settings: :mod:`dr_bench.experiments.tune_spec`).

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

from tqdm import tqdm

from dr_bench.experiments.executors import Executor, make_executor
from dr_bench.experiments.grid import check_folder
from dr_bench.experiments.scores import run_score
from dr_bench.experiments.tables import interval, write_tune_tables
from dr_bench.experiments.tasks import CALIBRATION_TASK, RUN_TASK
from dr_bench.experiments.tune_spec import TuneSpec, trial_spec
from dr_bench.io import atomic_write_json, locked_folder
from dr_bench.provenance import PROVENANCE_KEY, provenance
from dr_bench.learning_curve import read_curve
from dr_bench.training import default_threads

TUNE_FILE = "tune.json"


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


__all__ = ["TuneReport", "run_tune"]
