"""The benchmark of the seed report's Fig. 3 on both engines: configurations × backends × algorithms × seeds.

The grid and its configurations are :mod:`dr_bench.experiments.grid`; what a worker runs is
:mod:`dr_bench.experiments.tasks`; the tables and plots are :mod:`dr_bench.experiments.tables`.
This module is the driver. One results folder holds everything; re-running the same grid runs only
what is missing or failed::

    benchmark.json            the grid, its settings and every run's status (updated as runs finish)
    calibration/<engine>.json DROID's identified parameters (the cache; <engine>_real.npz is its data)
    runs/<config>_<engine>_<algo>_s<seed>/   one training run (dr_bench.training) + cross.json
    curves.csv, summary.csv, summary.md, curves_<algo>.png   (dr_bench.experiments.benchmark_report.write_reports)

A run is complete when its folder has ``metrics.json`` (written last by training) with finite scores and
``cross.json``, and has its ``model.zip`` unless it holds only the run's record (grid.is_complete).
Runs execute on :mod:`dr_bench.experiments.executors` (local process pool or Ray); a run that fails is recorded with
its error and does not stop the others. A DROID configuration's runs wait for its engine's calibration,
which runs as a task of its own on the same executor (once; the result is cached in the folder).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dr_bench.errors import SettingError
from dr_bench.experiments.executors import Executor, TaskOutcome, make_executor
from dr_bench.experiments.grid import (
    BENCHMARK_FILE,
    DIAGNOSED_CONFIGS,
    DROID_MODES,
    Grid,
    RunKey,
    calibration_of,
    calibration_path,
    check_folder,
    diagnosis_path,
    engines,
    is_complete,
    read_domain_file,
    run_folder,
)
from dr_bench.experiments.benchmark_report import (
    REPORT_STAGING, read_tuning, summary_rows, write_reports, write_tuning,
)
# the task targets of folders and scripts that name them here ("dr_bench.experiments.benchmark:execute_run")
from dr_bench.experiments.tasks import (  # noqa: F401
    CALIBRATION_TASK, DIAGNOSIS_TASK, RUN_TASK, execute_calibration, execute_diagnosis, execute_run,
)
from dr_bench.domain.scenarios import get_scenario
from dr_bench.io import atomic_write_json, atomic_write_text, locked_folder
from dr_bench.provenance import PROVENANCE_KEY, provenance
from dr_bench.training import default_threads


@dataclass
class BenchmarkReport:
    out: Path
    ran: list[str] = field(default_factory=list)  # runs executed now (and finished)
    skipped: list[str] = field(default_factory=list)  # complete before this call
    failed: dict[str, str] = field(default_factory=dict)  # run (or calibration) -> one-line error
    summary: list[dict[str, Any]] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)
    wall_seconds: float = 0.0


def run_benchmark(
    grid: Grid,
    out: str | Path,
    executor: str = "local",
    workers: int = 2,
    ray_address: str | None = None,
    ray_insecure: bool = False,
    progress: bool = True,
    droid_params: Mapping[str, str | Path] | None = None,
    echo: Callable[[str], None] | None = None,
    rerun: bool = False,
    threads: int | None = None,
    tuned_in: Sequence[str | Path] = (),
) -> BenchmarkReport:
    """Run the grid's missing runs in ``out`` and write the tables and plots; see the module doc.

    ``droid_params``: engine -> parameters file to use for ``droid`` instead of calibrating (it becomes
    the cache, so it must agree with a cache already there). ``threads``: cores each many-env run may use
    (None: the machine's cores shared among the ``workers``), so that workers x threads fits the machine.
    ``ray_insecure``: submit to a cluster at ``ray_address`` that runs without authentication.
    ``tuned_in``: the tuning folders that chose the grid's settings; their best settings must be the grid's,
    and the summary says whether the grid's seeds were held out from them.
    """
    out = Path(out)
    started = time.perf_counter()
    settings = check_folder(out, "benchmark", grid.settings(), BENCHMARK_FILE, merge=True)
    tunings = [read_tune_choice(path, grid) for path in tuned_in]
    # a second driver on this folder is refused, naming this one; report files a killed one was staging go
    with locked_folder(out, own_files=(REPORT_STAGING,)):
        _check_hyperparameters(out, grid)
        given = _given_droid_domains(out, droid_params or {})
        report = BenchmarkReport(out)
        keys = grid.runs()
        todo = [k for k in keys if not is_complete(run_folder(out, k))]
        report.skipped = [k.name for k in keys if k not in todo]
        # validates before writing
        executor_obj = make_executor(executor, workers, ray_address, ray_insecure) if todo else None
        status = _StatusFile(out, grid, settings, keys, report.skipped)
        out.mkdir(parents=True, exist_ok=True)
        for backend, domain in given.items():
            if not calibration_path(out, backend).is_file():
                atomic_write_json(calibration_path(out, backend),
                                  {"backend": backend, "source": "file", "file": str(droid_params[backend]),
                                   "domain": domain})
        status.save()
        if tunings:
            known = {t["folder"]: t for t in read_tuning(out)}
            write_tuning(out, list({**known, **{t["folder"]: t for t in tunings}}.values()))
        if executor_obj is not None:
            bar = tqdm(total=len(todo), unit="run", disable=not progress,
                       desc=f"benchmark ({executor_obj.describe()})")
            write = echo or (bar.write if progress else (lambda s: None))
            driver = _Driver(grid, out, report, status, bar, write, rerun, threads or default_threads(workers))
            try:
                with executor_obj as ex:
                    driver.run(ex, todo)
            finally:
                bar.close()
        report.summary = summary_rows(out)
        report.files = write_reports(out, grid, report.summary)
        report.wall_seconds = time.perf_counter() - started
        return report


def _check_hyperparameters(out: Path, grid: Grid) -> None:
    """Refuse a folder whose complete runs trained with other resolved hyperparameters than this grid's (a
    preset entry changed since they ran): their scores are not this grid's."""
    resolved = grid.hyperparameters()
    for key in grid.runs():
        path = run_folder(out, key) / "metrics.json"
        if not path.is_file():
            continue
        recorded = json.loads(path.read_text()).get("hyperparameters")
        if recorded is not None and recorded != resolved[key.algo]:
            diffs = sorted(k for k in set(recorded) | set(resolved[key.algo])
                           if recorded.get(k) != resolved[key.algo].get(k))
            raise ValueError(f"{path} records other {key.algo} hyperparameters than this grid resolves "
                             f"({', '.join(diffs)} differ); choose another output folder")


def _rate(value: Any) -> float | None:
    """A learning rate or rl-zoo3 schedule (``lin_5e-4``) as its initial value."""
    text = str(value).removeprefix("lin_")
    try:
        return float(text)
    except ValueError:
        return None


def read_tune_choice(path: str | Path, grid: Grid) -> dict[str, Any]:
    """A tuning folder's seeds and best settings, checked against the grid: each best φ, η and learning rate
    must be the grid's own (a benchmark names the tunings whose choices it runs)."""
    tune_file = Path(path) / "tune.json"
    try:
        data = json.loads(tune_file.read_text())
        seeds, best = list(data["tune"]["seeds"]), dict(data["best"])
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise SettingError("tuned_in", f"tuned_in {path}: not a readable tuning folder ({exc})") from None
    if not best:
        raise SettingError("tuned_in", f"tuned_in {path}: the tuning has no best setting yet")
    for algo, row in best.items():
        setting = row["setting"]
        if "phi" in setting and setting["phi"] != grid.phi:
            raise SettingError("tuned_in",
                               f"tuned_in {path} chose phi {setting['phi']}, but the grid's phi is {grid.phi}")
        eta = grid.calibration.settings.get("lr")
        if "eta" in setting and setting["eta"] != eta:
            raise SettingError("tuned_in", f"tuned_in {path} chose eta {setting['eta']}, but the grid's calibration lr "
                                           f"is {eta}")
        if "learning_rate" in setting and algo in grid.algos:
            mine = _rate(grid.hyperparameters()[algo].get("learning_rate"))
            if mine != _rate(setting["learning_rate"]):
                theirs = setting["learning_rate"]
                raise SettingError("tuned_in", f"tuned_in {path} chose {algo} learning rate {theirs}, but the grid "
                                               f"trains with {grid.hyperparameters()[algo].get('learning_rate')}")
    return {"folder": str(path), "backend": data["tune"].get("backend"), "seeds": seeds,
            "best": {algo: {"setting": row["setting"]} for algo, row in best.items()}}


def _given_droid_domains(out: Path, droid_params: Mapping[str, str | Path]) -> dict[str, dict[str, Any]]:
    """engine -> DROID's domain from the given files, checked against the folder's cache."""
    given = {}
    for backend, path in droid_params.items():
        if backend not in engines():
            raise SettingError("droid_params",
                               f"droid_params names unknown backend {backend!r}; valid: {', '.join(engines())}")
        given[backend] = read_domain_file(path)
        cached = calibration_path(out, backend)
        if cached.is_file() and json.loads(cached.read_text()).get("domain") != given[backend]:
            raise ValueError(f"{cached} holds other DROID parameters than {path}; choose another output folder")
    return given


class _StatusFile:
    """benchmark.json: the grid, its settings and every run's status, rewritten as runs finish."""

    def __init__(self, out: Path, grid: Grid, settings: dict[str, Any], keys: list[RunKey], complete: list[str]) -> None:
        self.path, self.grid, self.settings = out / BENCHMARK_FILE, grid, settings
        self.runs: dict[str, Any] = {}
        self.before: dict[str, Any] = {}  # the grid the folder held so far (its lists join this one's)
        if self.path.is_file():
            existing = json.loads(self.path.read_text())
            self.runs, self.before = existing.get("runs", {}), existing.get("grid", {})
        for k in keys:  # the folders say what is done: a run whose folder went missing is pending again
            if k.name not in complete:
                self.runs[k.name] = {"status": "pending"}
            elif self.runs.get(k.name, {}).get("status") != "ok":
                self.runs[k.name] = {"status": "ok"}

    def save(self) -> None:
        atomic_write_json(self.path, {"grid": self.describe(), "settings": self.settings, "runs": self.runs,
                                      PROVENANCE_KEY: provenance()})

    def describe(self) -> dict[str, Any]:
        """This grid, its lists (configs, engines, algorithms, seeds) joined to those of the grids that ran
        in the folder before: what the folder holds, not only what this call ran."""
        grid = self.grid.describe()
        for key in ("configs", "backends", "algos", "seeds"):
            earlier = list(self.before.get(key, []))
            grid[key] = earlier + [x for x in grid[key] if x not in earlier]
        return grid


class _Driver:
    """Submits the runs to do (and the DROID calibrations and diagnoses they wait for) and records each outcome."""

    def __init__(self, grid: Grid, out: Path, report: BenchmarkReport, status: _StatusFile, bar: Any,
                 write: Callable[[str], None], rerun: bool, threads: int) -> None:
        self.grid, self.out, self.report, self.status, self.bar, self.write = grid, out, report, status, bar, write
        self.rerun, self.threads = rerun, threads
        self.scenario = get_scenario(grid.scenario)
        # (engine, what it learns: a DROID configuration or "diagnosis") -> runs waiting for it
        self.waiting: dict[tuple[str, str], list[RunKey]] = {}

    def run(self, ex: Executor, todo: list[RunKey]) -> None:
        for key in todo:
            which = self.prerequisite(key)
            learned = self.learned(which) if which is not None else None
            if which is not None and learned is None:
                if which not in self.waiting:
                    ex.submit(("learn", *which), *self.learning_task(which))
                self.waiting.setdefault(which, []).append(key)
            else:
                ex.submit(key, RUN_TASK, self.payload(key, learned))
        for task, outcome in ex.results():
            if isinstance(task, tuple):  # a calibration or a diagnosis
                self.learned_from_data(ex, task[1:], outcome)
            else:
                self.finished(task, outcome)

    def payload(self, key: RunKey, learned: Mapping[str, Any] | None) -> dict[str, Any]:
        spec = self.grid.run_spec(key, learned)
        return {"spec": spec.as_dict(), "folder": str(run_folder(self.out, key).resolve()),
                "cross_backends": [b for b in engines() if b != key.backend], "cross_domain": spec.eval_domain,
                "cross_episodes": self.grid.cross_episodes or self.grid.eval_episodes, "rerun": self.rerun,
                "threads": self.threads}

    @staticmethod
    def prerequisite(key: RunKey) -> tuple[str, str] | None:
        """What a run waits for: its engine's calibration (DROID configurations) or diagnosis, or nothing."""
        if key.config in DROID_MODES:
            return key.backend, key.config
        if key.config in DIAGNOSED_CONFIGS:
            return key.backend, "diagnosis"
        return None

    def path_of(self, which: tuple[str, str]) -> Path:
        backend, what = which
        return diagnosis_path(self.out, backend) if what == "diagnosis" else calibration_path(self.out, backend, what)

    def learned(self, which: tuple[str, str]) -> dict[str, Any] | None:
        """The cached result: DROID's domain, or the diagnosis' whole fix (domain and intervals)."""
        path = self.path_of(which)
        if not path.is_file():
            return None
        record = json.loads(path.read_text())
        return record if which[1] == "diagnosis" else record["domain"]

    def learning_task(self, which: tuple[str, str]) -> tuple[str, dict[str, Any]]:
        backend, what = which
        payload = {"backend": backend, "path": str(self.path_of(which).resolve()),
                   "target": self.scenario.target, "start": self.scenario.source}
        if what == "diagnosis":
            return DIAGNOSIS_TASK, {**payload, "calibration": asdict(self.grid.calibration)}
        return CALIBRATION_TASK, {**payload, "calibration": asdict(calibration_of(self.grid, what))}

    def learned_from_data(self, ex: Executor, which: tuple[str, str], outcome: TaskOutcome) -> None:
        """A calibration or diagnosis finished: submit the runs that waited for it, or fail them with it."""
        label = f"{which[1]} on {which[0]}"
        if outcome.ok:
            learned = outcome.value if which[1] == "diagnosis" else outcome.value["domain"]
            shown = learned["domain"] if which[1] == "diagnosis" else learned
            self.write(f"{'diagnosis' if which[1] == 'diagnosis' else 'DROID'} ({label}): {_format_domain(shown)}")
            for key in self.waiting.pop(which, []):
                ex.submit(key, RUN_TASK, self.payload(key, learned))
            return
        kind = "diagnosis" if which[1] == "diagnosis" else "calibration"
        self.report.failed[f"{kind}_{which[1]}_{which[0]}"] = outcome.error
        self.write(f"{kind} ({label}) failed: {outcome.error}")
        for key in self.waiting.pop(which, []):
            self.report.failed[key.name] = f"{kind} failed: {outcome.error}"
            self.status.runs[key.name] = {"status": "failed", "error": self.report.failed[key.name]}
            self.bar.update(1)
        self.status.save()

    def finished(self, key: RunKey, outcome: TaskOutcome) -> None:
        folder = run_folder(self.out, key)
        if outcome.ok:
            for name, text in outcome.value.get("files", {}).items():  # a cluster without shared disk
                if not (folder / name).is_file():
                    atomic_write_text(folder / name, text)
            (folder / "error.txt").unlink(missing_ok=True)
            self.report.ran.append(key.name)
            self.status.runs[key.name] = {"status": "ok", "final_eval_mean": outcome.value["metrics"]["final_eval_mean"]}
        else:
            self.report.failed[key.name] = outcome.error
            self.status.runs[key.name] = {"status": "failed", "error": outcome.error}
            atomic_write_text(folder / "error.txt", outcome.error + "\n")
            self.write(f"run {key.name} failed: {outcome.error}")
        self.status.save()
        self.bar.update(1)
        self.bar.set_postfix(failed=len(self.report.failed))


def _format_domain(domain: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} {v:.3f}" for k, v in domain.items() if k != "preset")


__all__ = ["BenchmarkReport", "read_tune_choice", "run_benchmark"]
