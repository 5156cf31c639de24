"""The benchmark of the seed report's Fig. 3 on both engines: configurations × backends × algorithms × seeds.

Configurations (every run is evaluated on the *target* domain of its engine):

``lower``  train in the source domain (the simulator as it is)
``upper``  train in the target domain (as if training on the real robot)
``udr``    train in the source domain with uniform domain randomization (:func:`dr_bench.domain.randomization.udr`)
``droid``  train in the source domain with the masses that DROID identified from data collected in that
           engine's target domain (:func:`dr_bench.calibration.calibrate`), optionally with UDR around them

One results folder holds everything; re-running the same grid runs only what is missing or failed::

    benchmark.json            the grid, its settings and every run's status (updated as runs finish)
    calibration/<engine>.json DROID's identified parameters (the cache; <engine>_real.npz is its data)
    runs/<config>_<engine>_<algo>_s<seed>/   one training run (dr_bench.training) + cross.json
    curves.csv                every curve point: config, backend, algo, seed, episodes, timesteps, eval_mean, ...
    summary.csv, summary.md   final target return per (algo, engine, config): mean, std, 95 % t-interval over
                              seeds, and the same policies on the other engine's target domain
    curves_<algo>.png         one panel per engine, one line per configuration, band = min-max over seeds

A run is complete when its folder has ``metrics.json`` (written last by training) and ``cross.json``.
Runs execute on :mod:`dr_bench.experiments.executors` (local process pool or Ray); a run that fails is recorded with
its error and does not stop the others.

``tune`` (the seed report's hyperparameter grids, or an Optuna search) and ``bench_pool`` (the local
pool's speed-up) live here too.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from dataclasses import replace as dataclasses_replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from dr_bench.io import atomic_write_json, atomic_write_text
from dr_bench.provenance import PROVENANCE_KEY, provenance

CONFIGS = ("lower", "upper", "udr", "droid")
#: every configuration a grid may name: CONFIGS (the default grid) and the seed report's own DROID procedure
ALL_CONFIGS = (*CONFIGS, "droid-rollout")
CONFIG_DESCRIPTIONS = {
    "lower": "train source",
    "upper": "train target",
    "udr": "train source + UDR",
    "droid": "train source with DROID's masses (replay identification)",
    "droid-rollout": "train source with DROID's masses (rollout identification, the seed report's)",
}
#: the calibration mode each DROID configuration identifies its masses with
DROID_MODES = {"droid": None, "droid-rollout": "rollout"}  # None: the grid's Calibration.mode (replay)
BENCHMARK_FILE = "benchmark.json"
CURVE_COLUMNS = ("config", "backend", "algo", "seed", "episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std")
EVAL_SEED_OFFSET = 1_000_000  # as dr_bench.training: evaluations never reuse training reset seeds


def _engines() -> tuple[str, ...]:
    from backends.base import BACKENDS

    return tuple(sorted(BACKENDS))


def _algos() -> tuple[str, ...]:
    from dr_bench.agents import AGENTS

    return tuple(AGENTS)


def _positive_int(name: str, value: Any, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def _names(kind: str, values: Sequence[str], valid: Sequence[str]) -> tuple[str, ...]:
    values = tuple(values)
    if not values:
        raise ValueError(f"give at least one {kind}")
    for value in values:
        if value not in valid:
            raise ValueError(f"unknown {kind} {value!r}; valid: {', '.join(valid)}")
    if len(set(values)) != len(values):
        raise ValueError(f"a {kind} is named twice: {', '.join(values)}")
    return values


def _budget_check(timesteps: int | None, episodes: int | None) -> None:
    if (timesteps is None) == (episodes is None):
        raise ValueError("give exactly one budget: --timesteps N or --episodes N")
    _positive_int("--timesteps", timesteps, allow_none=True)
    _positive_int("--episodes", episodes, allow_none=True)


# ------------------------------------------------------------------------------------ the grid
DEFAULT_CALIBRATION_SETTINGS: dict[str, Any] = {"lr": 0.5}


@dataclass(frozen=True)
class Calibration:
    """How DROID's parameters are obtained for the ``droid`` configuration (per engine)."""

    method: str = "droid"  # dr_bench.calibration method: "droid" (the report's Algorithm 3) or "cmaes"
    mode: str = "replay"  # "replay" (reset to each real state) or "rollout" (the report's way)
    policy: str = "smooth"  # policy that collects the "real" data in the target domain: random, smooth, a model
    episodes: int = 100  # episodes of real data (the smooth policy: about 1,800 transitions)
    seed: int = 0  # seed of the collection and of the calibration
    # CalibrationSettings fields (iterations, step, lr, ...). DROID's lr 0.5: with calibrate()'s default (0.02)
    # 30 iterations move the torso only from 2.53 to 2.77 kg (truth 3.53); with 0.5 it reaches 3.48 kg.
    settings: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_CALIBRATION_SETTINGS))

    def __post_init__(self) -> None:
        _positive_int("calibration episodes", self.episodes)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"calibration seed must be an integer, got {self.seed!r}")
        from dr_bench.calibration import METHODS, MODES, CalibrationSettings

        if self.method not in METHODS:
            raise ValueError(f"unknown calibration method {self.method!r}; methods: {', '.join(METHODS)}")
        if self.mode not in MODES:
            raise ValueError(f"unknown calibration mode {self.mode!r}; modes: {', '.join(MODES)}")
        valid = {f for f in CalibrationSettings.__dataclass_fields__}
        unknown = sorted(set(self.settings) - valid)
        if unknown:
            raise ValueError(f"unknown calibration setting {unknown[0]!r}; settings: {', '.join(sorted(valid))}")
        CalibrationSettings(**self.settings)  # validates the values


@dataclass(frozen=True)
class RunKey:
    config: str
    backend: str
    algo: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.config}_{self.backend}_{self.algo}_s{self.seed}"


@dataclass(frozen=True)
class Grid:
    """A benchmark grid. Lists name what to run; the other fields define every run (see :meth:`settings`)."""

    configs: tuple[str, ...] = CONFIGS
    backends: tuple[str, ...] = ("mujoco", "pybullet")
    algos: tuple[str, ...] = ("ppo",)
    seeds: tuple[int, ...] = (0, 1, 2)
    timesteps: int | None = None
    episodes: int | None = None
    eval_every: int = 100  # K: training episodes between evaluations on the target domain
    eval_episodes: int = 50  # E: deterministic episodes per evaluation
    phi: float = 0.5  # UDR's spread
    droid_udr: bool = False  # droid: also randomize (UDR with phi) around the identified masses
    algo_config: dict[str, dict[str, Any]] = field(default_factory=dict)  # per algorithm: hyperparameter overrides
    calibration: Calibration = field(default_factory=Calibration)
    cross_episodes: int | None = None  # episodes on the other engine's target (None: eval_episodes)
    final_episodes: int | None = None  # episodes of each run's last point, after training (None: eval_episodes)

    def __post_init__(self) -> None:
        object.__setattr__(self, "configs", _names("configuration", self.configs, ALL_CONFIGS))
        object.__setattr__(self, "backends", _names("backend", self.backends, _engines()))
        object.__setattr__(self, "algos", _names("algorithm", self.algos, _algos()))
        seeds = tuple(self.seeds)
        if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
            raise ValueError(f"seeds must be non-negative integers, got {list(seeds)}")
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"a seed is named twice: {list(seeds)}")
        object.__setattr__(self, "seeds", seeds)
        _budget_check(self.timesteps, self.episodes)
        _positive_int("--eval-every", self.eval_every)
        _positive_int("--eval-episodes", self.eval_episodes)
        _positive_int("cross_episodes", self.cross_episodes, allow_none=True)
        _positive_int("--final-episodes", self.final_episodes, allow_none=True)
        from dr_bench.domain.randomization import udr

        udr(self.phi)  # validates phi in (0, 1)
        unknown = sorted(set(self.algo_config) - set(_algos()))
        if unknown:
            raise ValueError(f"algo_config names unknown algorithm(s) {', '.join(unknown)}")
        if isinstance(self.calibration, Mapping):
            object.__setattr__(self, "calibration", Calibration(**self.calibration))

    def runs(self) -> list[RunKey]:
        return [RunKey(c, b, a, s) for a in self.algos for b in self.backends for c in self.configs for s in self.seeds]

    def settings(self) -> dict[str, Any]:
        """What makes two grids' runs the same runs (a results folder keeps one set of settings)."""
        data = {"timesteps": self.timesteps, "episodes": self.episodes, "eval_every": self.eval_every,
                "eval_episodes": self.eval_episodes, "phi": self.phi, "droid_udr": self.droid_udr,
                "algo_config": self.algo_config, "calibration": asdict(self.calibration),
                "cross_episodes": self.cross_episodes or self.eval_episodes}
        if self.final_episodes is not None:  # folders made before the setting existed keep their settings
            data["final_episodes"] = self.final_episodes
        return json.loads(json.dumps(data))

    def describe(self) -> dict[str, Any]:
        return {"configs": list(self.configs), "backends": list(self.backends), "algos": list(self.algos),
                "seeds": list(self.seeds), **self.settings()}

    def run_spec(self, key: RunKey, droid_domain: Mapping[str, Any] | None = None) -> Any:
        from dr_bench.domain.randomization import udr
        from dr_bench.training import RunSpec

        randomizer = None
        if key.config == "lower":
            train_domain: str | dict[str, Any] = "source"
        elif key.config == "upper":
            train_domain = "target"
        elif key.config == "udr":
            train_domain = "source"
            randomizer = udr(self.phi, base="source").describe()
        else:  # droid, droid-rollout
            if droid_domain is None:
                raise ValueError(f"{key.name}: DROID's parameters for {key.backend} are not known yet")
            train_domain = dict(droid_domain)
            if self.droid_udr:
                randomizer = udr(self.phi, base=train_domain).describe()
        return RunSpec(algo=key.algo, backend=key.backend, train_domain=train_domain, eval_domain="target",
                       timesteps=self.timesteps, episodes=self.episodes, seed=key.seed, eval_every=self.eval_every,
                       eval_episodes=self.eval_episodes, config=dict(self.algo_config.get(key.algo, {})),
                       randomizer=randomizer, final_episodes=self.final_episodes)


# ------------------------------------------------------------------------------------ tasks (run in workers)
_SMALL_FILES = ("spec.json", "curve.csv", "metrics.json", "cross.json")


RUN_RECORDING = "eval.rrd"


def execute_run(payload: Mapping[str, Any]) -> dict[str, Any]:
    """One run: train (or resume, or skip if complete), then evaluate on the other engines' target domain."""
    from dr_bench.training import RunSpec, evaluate_model, train

    spec = RunSpec(**payload["spec"])
    folder = Path(payload["folder"])
    # --rerun: each run records its final evaluation episodes beside its model (one recording per run).
    metrics = train(spec, folder, progress=False, rerun=folder / RUN_RECORDING if payload.get("rerun") else None,
                    threads=payload.get("threads"))
    cross_path = folder / "cross.json"
    if cross_path.is_file():
        cross = json.loads(cross_path.read_text())
    else:
        cross = {}
        for other in payload["cross_backends"]:
            result = evaluate_model(folder / "model.zip", other, "target", int(payload["cross_episodes"]),
                                    EVAL_SEED_OFFSET + spec.seed)
            cross[other] = {k: result[k] for k in ("return_mean", "return_std", "return_min", "return_max",
                                                   "length_mean", "episodes")}
        atomic_write_json(cross_path, cross)
    files = {name: (folder / name).read_text() for name in _SMALL_FILES if (folder / name).is_file()}
    return {"metrics": metrics, "cross": cross, "files": files}


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def execute_calibration(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Collect "real" data in the target domain of one engine, calibrate the masses, write the cache file."""
    from dr_bench.calibration import calibrate
    from dr_bench.rollout.collection import collect
    from dr_bench.rollout.transitions import write_transitions

    backend, path = payload["backend"], Path(payload["path"])
    c = payload["calibration"]
    started = time.perf_counter()
    real = collect(backend, "target", policy=c["policy"], episodes=int(c["episodes"]), seed=int(c["seed"]))
    write_transitions(path.with_name(f"{backend}_real.npz"), real)
    settings = {"threads": 1, **c["settings"]}  # one thread per worker, as the training runs
    result = calibrate(real, backend=backend, method=c["method"], mode=c["mode"], settings=settings,
                       seed=int(c["seed"]))
    record = {"backend": backend, "source": "calibrate", "calibration": dict(c), "domain": result.domain(),
              "result": _jsonable(result.as_dict()), "wall_seconds": time.perf_counter() - started,
              PROVENANCE_KEY: provenance()}
    atomic_write_json(path, record)
    return record


# ------------------------------------------------------------------------------------ the driver
@dataclass
class BenchmarkReport:
    out: Path
    ran: list[str] = field(default_factory=list)  # runs executed now (and finished)
    skipped: list[str] = field(default_factory=list)  # complete before this call
    failed: dict[str, str] = field(default_factory=dict)  # run (or calibration) -> one-line error
    summary: list[dict[str, Any]] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)
    wall_seconds: float = 0.0


def run_folder(out: Path, key: RunKey) -> Path:
    return out / "runs" / key.name


def is_complete(folder: Path) -> bool:
    return (folder / "metrics.json").is_file() and (folder / "cross.json").is_file()


def calibration_path(out: Path, backend: str, config: str = "droid") -> Path:
    """The cache of a DROID configuration's identified parameters (``droid``: ``<engine>.json``)."""
    suffix = "" if config == "droid" else "_" + config.removeprefix("droid-")
    return out / "calibration" / f"{backend}{suffix}.json"


def calibration_of(grid: Grid, config: str) -> Calibration:
    """How a DROID configuration identifies its masses: the grid's calibration, in that config's mode."""
    mode = DROID_MODES[config]
    return grid.calibration if mode is None else dataclasses_replace(grid.calibration, mode=mode)


def read_domain_file(path: str | Path) -> dict[str, Any]:
    """DROID's domain from a JSON file (``dr-bench calibrate``'s output or a mapping of parameters);
    a mapping without a preset is taken on top of the source domain."""
    from dr_bench.domain.parameters import load_domain_file

    domain = load_domain_file(path)
    return domain if "preset" in domain else {"preset": "source", **domain}


def _check_folder(out: Path, kind: str, settings: Mapping[str, Any], file: str) -> None:
    path = out / file
    if path.is_file():
        try:
            existing = json.loads(path.read_text()).get("settings")
        except (json.JSONDecodeError, AttributeError):
            raise ValueError(f"{path} is not readable; choose another output folder") from None
        if existing != settings:
            there = existing if isinstance(existing, dict) else {}
            diffs = [f"{k} {there.get(k)!r} there, {settings.get(k)!r} here"
                     for k in settings if there.get(k) != settings.get(k)]
            raise ValueError(f"{out} holds a {kind} with other settings ({'; '.join(diffs)}); choose another --out")
    elif out.exists() and not out.is_dir():
        raise ValueError(f"{out} exists and is not a folder")


def run_benchmark(
    grid: Grid,
    out: str | Path,
    executor: str = "local",
    workers: int = 2,
    ray_address: str | None = None,
    progress: bool = True,
    droid_params: Mapping[str, str | Path] | None = None,
    echo: Callable[[str], None] | None = None,
    rerun: bool = False,
    threads: int | None = None,
) -> BenchmarkReport:
    """Run the grid's missing runs in ``out`` and write the tables and plots; see the module doc.

    ``droid_params``: engine -> parameters file to use for ``droid`` instead of calibrating (it becomes
    the cache, so it must agree with a cache already there). ``threads``: cores each many-env run may use
    (None: the machine's cores shared among the ``workers``), so that workers x threads fits the machine.
    """
    from tqdm import tqdm

    from dr_bench.experiments.executors import make_executor

    out = Path(out)
    started = time.perf_counter()
    settings = grid.settings()
    _check_folder(out, "benchmark", settings, BENCHMARK_FILE)
    given = {}
    for backend, path in (droid_params or {}).items():
        if backend not in _engines():
            raise ValueError(f"--droid-params names unknown backend {backend!r}; valid: {', '.join(_engines())}")
        given[backend] = read_domain_file(path)
        cached = calibration_path(out, backend)
        if cached.is_file() and json.loads(cached.read_text()).get("domain") != given[backend]:
            raise ValueError(f"{cached} holds other DROID parameters than {path}; choose another --out")
    report = BenchmarkReport(out)
    from dr_bench.training import default_threads

    run_threads = threads or default_threads(workers)
    keys = grid.runs()
    todo = [k for k in keys if not is_complete(run_folder(out, k))]
    report.skipped = [k.name for k in keys if k not in todo]
    executor_obj = make_executor(executor, workers, ray_address) if todo else None  # validates before writing
    status: dict[str, Any] = {}
    if (out / BENCHMARK_FILE).is_file():
        status = json.loads((out / BENCHMARK_FILE).read_text()).get("runs", {})
    for k in keys:
        status.setdefault(k.name, {"status": "pending"})
        if k.name in report.skipped:
            status[k.name] = {"status": "ok"}

    def save_status() -> None:
        atomic_write_json(out / BENCHMARK_FILE, {"grid": grid.describe(), "settings": settings, "runs": status,
                                                 PROVENANCE_KEY: provenance()})

    out.mkdir(parents=True, exist_ok=True)
    for backend, domain in given.items():
        if not calibration_path(out, backend).is_file():
            atomic_write_json(calibration_path(out, backend), {"backend": backend, "source": "file",
                                                               "file": str(droid_params[backend]), "domain": domain})
    save_status()
    if executor_obj is None:
        report.files = write_reports(out, grid)
        report.summary = _summary_rows(out, grid)
        report.wall_seconds = time.perf_counter() - started
        return report

    def payload(key: RunKey, droid_domain: Mapping[str, Any] | None) -> dict[str, Any]:
        spec = grid.run_spec(key, droid_domain)
        return {"spec": spec.as_dict(), "folder": str(run_folder(out, key).resolve()),
                "cross_backends": [b for b in _engines() if b != key.backend],
                "cross_episodes": grid.cross_episodes or grid.eval_episodes, "rerun": rerun,
                "threads": run_threads}

    def droid_domain(key: RunKey) -> dict[str, Any] | None:
        if key.config not in DROID_MODES:
            return None
        path = calibration_path(out, key.backend, key.config)
        return json.loads(path.read_text())["domain"] if path.is_file() else None

    waiting: dict[tuple[str, str], list[RunKey]] = {}  # (engine, configuration) -> runs waiting for DROID
    bar = tqdm(total=len(todo), unit="run", disable=not progress, desc=f"benchmark ({executor_obj.describe()})")
    write = echo or (bar.write if progress else (lambda s: None))
    try:
        with executor_obj as ex:
            for key in todo:
                if key.config in DROID_MODES and droid_domain(key) is None:
                    which = (key.backend, key.config)
                    if which not in waiting:
                        ex.submit(("calibration", *which), "dr_bench.experiments.benchmark:execute_calibration",
                                  {"backend": key.backend,
                                   "path": str(calibration_path(out, key.backend, key.config).resolve()),
                                   "calibration": asdict(calibration_of(grid, key.config))})
                    waiting.setdefault(which, []).append(key)
                else:
                    ex.submit(key, "dr_bench.experiments.benchmark:execute_run", payload(key, droid_domain(key)))
            for task, outcome in ex.results():
                if isinstance(task, tuple):  # a calibration
                    which = task[1:]
                    label = f"{which[1]} on {which[0]}"
                    if outcome.ok:
                        write(f"DROID ({label}): {_format_domain(outcome.value['domain'])}")
                        for key in waiting.pop(which, []):
                            ex.submit(key, "dr_bench.experiments.benchmark:execute_run", payload(key, outcome.value["domain"]))
                    else:
                        report.failed[f"calibration_{which[1]}_{which[0]}"] = outcome.error
                        write(f"calibration ({label}) failed: {outcome.error}")
                        for key in waiting.pop(which, []):
                            report.failed[key.name] = f"calibration failed: {outcome.error}"
                            status[key.name] = {"status": "failed", "error": report.failed[key.name]}
                            bar.update(1)
                        save_status()
                    continue
                folder = run_folder(out, task)
                if outcome.ok:
                    for name, text in outcome.value.get("files", {}).items():  # a cluster without shared disk
                        if not (folder / name).is_file():
                            atomic_write_text(folder / name, text)
                    (folder / "error.txt").unlink(missing_ok=True)
                    report.ran.append(task.name)
                    status[task.name] = {"status": "ok",
                                         "final_eval_mean": outcome.value["metrics"]["final_eval_mean"]}
                else:
                    report.failed[task.name] = outcome.error
                    status[task.name] = {"status": "failed", "error": outcome.error}
                    atomic_write_text(folder / "error.txt", outcome.error + "\n")
                    write(f"run {task.name} failed: {outcome.error}")
                save_status()
                bar.update(1)
                bar.set_postfix(failed=len(report.failed))
    finally:
        bar.close()
    report.files = write_reports(out, grid)
    report.summary = _summary_rows(out, grid)
    report.wall_seconds = time.perf_counter() - started
    return report


def _format_domain(domain: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} {v:.3f}" for k, v in domain.items() if k != "preset")


# ------------------------------------------------------------------------------------ reports
def _records(out: Path, grid: Grid) -> list[tuple[RunKey, Any, dict[str, Any]]]:
    from dr_bench.experiments.tables import RunRecord
    from dr_bench.training import read_curve

    records = []
    for key in grid.runs():
        folder = run_folder(out, key)
        if not is_complete(folder):
            continue
        spec = json.loads((folder / "spec.json").read_text())
        record = RunRecord(folder, {**spec, "configuration": key.config}, json.loads((folder / "metrics.json").read_text()),
                           read_curve(folder / "curve.csv"))
        records.append((key, record, json.loads((folder / "cross.json").read_text())))
    return records


def _summary_rows(out: Path, grid: Grid) -> list[dict[str, Any]]:
    from dr_bench.experiments.tables import interval

    records = _records(out, grid)
    rows = []
    for algo, backend, config in itertools.product(grid.algos, grid.backends, grid.configs):
        members = [(k, r, c) for k, r, c in records if (k.algo, k.backend, k.config) == (algo, backend, config)]
        if not members:
            continue
        final = interval([r.metrics["final_eval_mean"] for _, r, _ in members])
        row = {"algo": algo, "backend": backend, "config": config, "seeds": [k.seed for k, _, _ in members],
               "n": final["n"], "target_mean": final["mean"], "target_std": final["std"],
               "target_ci_low": final["ci_low"], "target_ci_high": final["ci_high"],
               "target_per_seed": [r.metrics["final_eval_mean"] for _, r, _ in members],
               "timesteps_mean": sum(r.metrics["timesteps"] for _, r, _ in members) / len(members),
               "episodes_mean": sum(r.metrics["episodes"] for _, r, _ in members) / len(members)}
        others = sorted({o for _, _, c in members for o in c})
        for other in others:
            cross = interval([c[other]["return_mean"] for _, _, c in members if other in c])
            row.update({"cross_backend": other, "cross_mean": cross["mean"], "cross_std": cross["std"],
                        "cross_ci_low": cross["ci_low"], "cross_ci_high": cross["ci_high"]})
        rows.append(row)
    return rows


SUMMARY_COLUMNS = ("algo", "backend", "config", "n", "target_mean", "target_std", "target_ci_low", "target_ci_high",
                   "cross_backend", "cross_mean", "cross_std", "cross_ci_low", "cross_ci_high", "timesteps_mean",
                   "episodes_mean", "seeds", "target_per_seed")


def _cell(value: Any) -> Any:
    if isinstance(value, list):
        return " ".join(f"{v:.1f}" if isinstance(v, float) else str(v) for v in value)
    if isinstance(value, float):
        return "" if math.isnan(value) else round(value, 3)
    return value


def _fmt(value: float, digits: int = 0) -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:,.{digits}f}"


def summary_markdown(rows: Sequence[Mapping[str, Any]], grid: Grid) -> str:
    budget = f"{grid.timesteps:,} timesteps" if grid.timesteps else f"{grid.episodes:,} episodes"
    lines = [f"Final return on the target domain ({budget} per run; evaluation every {grid.eval_every} episodes, "
             f"{grid.eval_episodes} deterministic episodes; mean ± std and 95 % t-interval over seeds). "
             "The last two columns: the same policies on the other engine's target domain.", "",
             "| algo | engine | config | seeds | target return | 95 % interval | per seed | other engine | "
             "other engine's target | 95 % interval |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['algo']} | {r['backend']} | {r['config']} | {r['n']} | {_fmt(r['target_mean'])} ± {_fmt(r['target_std'])} "
            f"| [{_fmt(r['target_ci_low'])}, {_fmt(r['target_ci_high'])}] | "
            f"{', '.join(_fmt(v) for v in r['target_per_seed'])} | {r.get('cross_backend', '')} | "
            f"{_fmt(r.get('cross_mean'))} ± {_fmt(r.get('cross_std'))} | "
            f"[{_fmt(r.get('cross_ci_low'))}, {_fmt(r.get('cross_ci_high'))}] |")
    return "\n".join(lines) + "\n"


def write_reports(out: Path, grid: Grid) -> dict[str, Path]:
    """curves.csv, summary.csv, summary.md and one curves_<algo>.png from the grid's complete runs."""
    from dr_bench.experiments.tables import plot_curves

    records = _records(out, grid)
    files: dict[str, Path] = {}
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CURVE_COLUMNS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for key, record, _ in records:
        for point in record.curve:
            writer.writerow({"config": key.config, "backend": key.backend, "algo": key.algo, "seed": key.seed,
                             **{k: int(v) if k in ("episodes", "timesteps") else v for k, v in point.items()}})
    files["curves"] = atomic_write_text(out / "curves.csv", buffer.getvalue())
    rows = _summary_rows(out, grid)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=SUMMARY_COLUMNS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k, "")) for k in SUMMARY_COLUMNS})
    files["summary_csv"] = atomic_write_text(out / "summary.csv", buffer.getvalue())
    files["summary_md"] = atomic_write_text(out / "summary.md", summary_markdown(rows, grid))
    for algo in grid.algos:
        members = [r for k, r, _ in records if k.algo == algo]
        if members:
            files[f"plot_{algo}"] = plot_curves(members, panel_by="backend", line_by=["configuration"],
                                                out=out / f"curves_{algo}.png",
                                                # the budget's unit: every seed's curve reaches its end
                                                x="timesteps" if grid.timesteps else "episodes",
                                                title=f"{algo.upper()}: return on the target domain",
                                                ylabel="return on the target domain")
    return files


# ------------------------------------------------------------------------------------ pool speed
def timed_execute_run(payload: Mapping[str, Any]) -> dict[str, float]:
    """:func:`execute_run` with its process's wall and CPU seconds (for :func:`bench_pool`)."""
    import resource

    started = time.perf_counter()
    execute_run(payload)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return {"wall": time.perf_counter() - started, "cpu": usage.ru_utime + usage.ru_stime}


def bench_pool(runs: int = 4, timesteps: int = 4000, algo: str = "ppo", workers: int = 2, rounds: int = 3,
               out: str | Path | None = "results/pool_speed.json", echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Wall time of ``runs`` equal short runs on the local pool against the same runs one after another.

    Both sides use the same executor (a fresh process per run), so the ratio measures the parallelism
    and nothing else; the runs are identical (same seed) so every run does the same work. The two sides
    alternate for ``rounds`` rounds and the median of the per-round ratios is reported: this machine's
    neighbours change its speed by tens of percent from minute to minute, and a ratio taken from two
    phases minutes apart measures that as much as the pool.

    ``cpu_inflation`` (a run's CPU seconds in the pool over those alone) says how much slower each core
    got while both were busy; ``inflation / workers`` is the best ratio the pool could reach.
    """
    from dr_bench.experiments.executors import LocalExecutor
    from dr_bench.training import RunSpec

    _positive_int("--bench-runs", runs)
    _positive_int("--bench-timesteps", timesteps)
    _positive_int("--workers", workers)
    _positive_int("--bench-rounds", rounds)
    _names("algorithm", [algo], _algos())
    spec = RunSpec(algo=algo, backend="mujoco", train_domain="source", eval_domain="target", timesteps=timesteps,
                   eval_every=10**9, eval_episodes=5, seed=0)
    measured: list[dict[str, Any]] = []
    scratch = Path(tempfile.mkdtemp(prefix="dr-bench-pool-"))
    try:
        with LocalExecutor(1) as ex:  # start the fork server (it imports the kit once) outside the timings
            ex.submit("warm-up", "os:getpid")
            list(ex.results())
        for round_index in range(rounds):
            row: dict[str, Any] = {}
            for mode, n in (("pool", workers), ("sequential", 1)):
                load = [round(x, 2) for x in os.getloadavg()]
                t0 = time.perf_counter()
                with LocalExecutor(n) as ex:
                    for i in range(runs):
                        ex.submit(i, "dr_bench.experiments.benchmark:timed_execute_run",
                                  {"spec": spec.as_dict(), "folder": str(scratch / f"{round_index}_{mode}_{i}"),
                                   "cross_backends": [], "cross_episodes": 1})
                    outcomes = [o for _, o in ex.results()]
                errors = [o.error for o in outcomes if not o.ok]
                if errors:
                    raise RuntimeError(f"a pool-speed run failed: {errors[0]}")
                row[mode] = {"seconds": round(time.perf_counter() - t0, 2), "load_average_before": load,
                             "wall_per_run": [round(o.value["wall"], 2) for o in outcomes],
                             "cpu_per_run": [round(o.value["cpu"], 2) for o in outcomes]}
            row["ratio"] = round(row["pool"]["seconds"] / row["sequential"]["seconds"], 3)
            row["cpu_inflation"] = round(sum(row["pool"]["cpu_per_run"]) / sum(row["sequential"]["cpu_per_run"]), 3)
            measured.append(row)
            echo(f"round {round_index + 1}/{rounds}: {runs} runs of {algo} ({timesteps:,} timesteps each): "
                 f"pool ({workers} at a time) {row['pool']['seconds']:.1f} s, sequential {row['sequential']['seconds']:.1f} s, "
                 f"ratio {row['ratio']:.2f}; CPU per run {row['cpu_inflation']:.2f}x in the pool")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    ratio = round(statistics.median(r["ratio"] for r in measured), 3)
    inflation = round(statistics.median(r["cpu_inflation"] for r in measured), 3)
    result = {"runs": runs, "algo": algo, "timesteps_per_run": timesteps, "workers": workers, "rounds": rounds,
              "cpu_count": os.cpu_count(), "ratio": ratio, "ratios": [r["ratio"] for r in measured],
              "goal": 0.6, "cpu_inflation": inflation, "best_possible_ratio": round(inflation / workers, 3),
              "per_round": measured, "date": time.strftime("%Y-%m-%d"),
              "note": "ratio: median over rounds of pool wall / sequential wall. cpu_inflation: a run's CPU seconds "
                      "in the pool over alone (cores slowed by sharing); best_possible_ratio = inflation / workers"}
    echo(f"pool / sequential wall time = {ratio:.2f} (median of {rounds} rounds: "
         f"{', '.join(f'{r:.2f}' for r in result['ratios'])}; goal <= 0.6); "
         f"CPU per run {inflation:.2f}x in the pool, so {inflation / workers:.2f} is the best a pool could reach")
    if out is not None:
        atomic_write_json(out, result)
    return result


# ------------------------------------------------------------------------------------ tune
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
#: grids of the sim-to-real methods (the seed report's): UDR's spread φ, DROID's learning rate η
METHOD_GRIDS: dict[str, dict[str, list[Any]]] = {"udr": {"phi": [0.5, 0.25, 0.75]},
                                                 "droid": {"eta": [1e-4, 1e-3, 5e-3, 5e-4]}}
#: how a tuning picks the best setting from its seeds' final returns: the lower end of the 95 % t-interval
#: of the mean (a setting must be good on every seed, not on one lucky one), the interquartile mean, or
#: the plain mean
SELECTIONS = ("lcb", "iqm", "mean")
METHOD_KEYS = ("phi", "eta")
TUNE_FILE = "tune.json"


@dataclass(frozen=True)
class TuneSpec:
    algos: tuple[str, ...] = ("a2c",)
    stages: tuple[dict[str, tuple[Any, ...]], ...] | None = None  # None: TUNE_GRIDS[algo] per algorithm
    methods: tuple[str, ...] = ()  # also search "udr" (φ) and/or "droid" (η) after the algorithm's grid
    search: str = "grid"  # "grid" (staged) or "optuna"
    trials: int = 20  # optuna: trials per algorithm
    backend: str = "mujoco"
    seeds: tuple[int, ...] = (0, 1, 2)
    timesteps: int | None = None
    episodes: int | None = None
    eval_every: int = 100
    eval_episodes: int = 50
    train_domain: str = "source"
    eval_domain: str | None = None  # None: "target" when φ or η is searched, else "source"
    calibration: Calibration = field(default_factory=Calibration)
    algo_config: dict[str, dict[str, Any]] = field(default_factory=dict)  # per algorithm: fixed overrides
    select: str = "lcb"  # SELECTIONS
    final_episodes: int | None = None  # episodes of each run's last point (None: eval_episodes)

    def __post_init__(self) -> None:
        object.__setattr__(self, "algos", _names("algorithm", self.algos, _algos()))
        _names("backend", [self.backend], _engines())
        if self.methods:
            object.__setattr__(self, "methods", _names("method grid", self.methods, tuple(METHOD_GRIDS)))
        if self.search not in ("grid", "optuna"):
            raise ValueError(f"unknown search {self.search!r}; valid: grid, optuna")
        if self.select not in SELECTIONS:
            raise ValueError(f"unknown selection {self.select!r}; valid: {', '.join(SELECTIONS)}")
        _positive_int("--final-episodes", self.final_episodes, allow_none=True)
        unknown = sorted(set(self.algo_config) - set(_algos()))
        if unknown:
            raise ValueError(f"algo_config names unknown algorithm(s) {', '.join(unknown)}")
        _positive_int("--trials", self.trials)
        seeds = tuple(self.seeds)
        if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
            raise ValueError(f"seeds must be non-negative integers, got {list(seeds)}")
        object.__setattr__(self, "seeds", seeds)
        _budget_check(self.timesteps, self.episodes)
        _positive_int("--eval-every", self.eval_every)
        _positive_int("--eval-episodes", self.eval_episodes)
        from dr_bench.domain.parameters import resolve_domain
        from dr_bench.domain.randomization import udr

        resolve_domain(self.train_domain)
        if self.eval_domain is not None:
            resolve_domain(self.eval_domain)
        if self.stages is not None:
            stages = []
            for stage in self.stages:
                if not stage:
                    raise ValueError("a tuning stage needs at least one parameter")
                checked = {}
                for name, values in stage.items():
                    values = tuple(values)
                    if not values:
                        raise ValueError(f"--param {name} needs at least one value")
                    checked[name] = values
                stages.append(checked)
            object.__setattr__(self, "stages", tuple(stages))
        for algo in self.algos:
            for stage in self.stages_for(algo):
                for value in stage.get("phi", ()):
                    udr(value)  # phi in (0, 1)
                for value in stage.get("eta", ()):
                    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                        raise ValueError(f"DROID's eta must be a positive number, got {value!r}")
                _trial_spec(self, algo, {k: v[0] for k, v in stage.items()}, self.seeds[0], None)  # validates names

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
            **({"final_episodes": self.final_episodes} if self.final_episodes is not None else {})}))

    def score(self, row: Mapping[str, Any]) -> float:
        """The selection score of a trial row (higher is better)."""
        values = np.asarray(row["per_seed"], dtype=float)
        if self.select == "mean":
            return float(values.mean())
        if self.select == "iqm":
            return float(stats.trim_mean(values, 0.25))
        return float(row["ci_low"]) if len(values) > 1 else float(values.mean())


def _algo_config(algo: str, setting: Mapping[str, Any], base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A trial's hyperparameters (PPO: zoo keys become overrides) on top of the tuning's fixed ones."""
    hyper = {k: v for k, v in setting.items() if k not in METHOD_KEYS}
    config: dict[str, Any] = dict(base or {})
    if algo != "ppo":
        return {**config, **hyper}
    if "learning_rate" in hyper:
        config["learning_rate"] = hyper.pop("learning_rate")
    if hyper:  # other zoo keys: gamma, batch_size, n_steps, ent_coef, ...
        config["overrides"] = {**dict(config.get("overrides") or {}), **hyper}
    return config


def _trial_spec(tune: TuneSpec, algo: str, setting: Mapping[str, Any], seed: int,
                droid_domain: Mapping[str, Any] | None) -> Any:
    from dr_bench.agents import agent_class
    from dr_bench.domain.randomization import udr
    from dr_bench.training import RunSpec

    config = _algo_config(algo, setting, tune.algo_config.get(algo))
    agent_class(algo)._coerce_config(config)  # unknown hyperparameter names: a clear error now
    train_domain: str | dict[str, Any] = tune.train_domain
    if "eta" in setting:
        train_domain = dict(droid_domain) if droid_domain is not None else {"preset": tune.train_domain}
    randomizer = udr(setting["phi"], base=train_domain).describe() if "phi" in setting else None
    return RunSpec(algo=algo, backend=tune.backend, train_domain=train_domain, eval_domain=tune.eval_domain_for(algo),
                   timesteps=tune.timesteps, episodes=tune.episodes, seed=seed, eval_every=tune.eval_every,
                   eval_episodes=tune.eval_episodes, config=config, randomizer=randomizer,
                   final_episodes=tune.final_episodes)


def _slug(setting: Mapping[str, Any]) -> str:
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


class _TuneRunner:
    """Runs settings (all seeds each) on one executor; DROID calibrations per η are cached in the folder."""

    def __init__(self, tune: TuneSpec, out: Path, executor: Any, report: TuneReport, bar: Any, write: Callable,
                 threads: int) -> None:
        self.tune, self.out, self.ex, self.report, self.bar, self.write = tune, out, executor, report, bar, write
        self.threads = threads

    def calibration_path(self, eta: float) -> Path:
        return self.out / "calibration" / f"{self.tune.backend}_eta{eta:g}.json"

    def calibrate(self, etas: Iterable[float]) -> dict[float, dict[str, Any]]:
        domains: dict[float, dict[str, Any]] = {}
        for eta in sorted(set(etas)):
            path = self.calibration_path(eta)
            if path.is_file():
                domains[eta] = json.loads(path.read_text())["domain"]
                continue
            c = asdict(self.tune.calibration)
            c["settings"] = {**c["settings"], "lr": float(eta)}
            self.ex.submit(eta, "dr_bench.experiments.benchmark:execute_calibration",
                           {"backend": self.tune.backend, "path": str(path.resolve()), "calibration": c})
        for eta, outcome in self.ex.results():
            if outcome.ok:
                domains[eta] = outcome.value["domain"]
            else:
                self.report.failed[f"calibration eta={eta:g}"] = outcome.error
                self.write(f"calibration with eta={eta:g} failed: {outcome.error}")
        return domains

    def evaluate(self, algo: str, stage: int, settings: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
        """Train every setting on every seed; rows with the score (mean final eval over seeds)."""
        from dr_bench.experiments.tables import interval

        domains = self.calibrate([s["eta"] for s in settings if "eta" in s])
        scores: dict[int, dict[int, float]] = {i: {} for i in range(len(settings))}
        errors: dict[int, str] = {}
        for i, setting in enumerate(settings):
            if "eta" in setting and setting["eta"] not in domains:
                errors[i] = "DROID calibration failed"
                continue
            for seed in self.tune.seeds:
                spec = _trial_spec(self.tune, algo, setting, seed, domains.get(setting.get("eta")))
                folder = self.out / "runs" / algo / f"{_slug(setting)}_s{seed}"
                if (folder / "metrics.json").is_file():
                    metrics = json.loads((folder / "metrics.json").read_text())
                    if metrics.get("spec") == spec.as_dict():
                        scores[i][seed] = float(metrics["final_eval_mean"])
                        continue
                self.ex.submit((i, seed), "dr_bench.experiments.benchmark:execute_run",
                               {"spec": spec.as_dict(), "folder": str(folder.resolve()), "cross_backends": [],
                                "cross_episodes": 1, "threads": self.threads})
                self.bar.total = (self.bar.total or 0) + 1
                self.bar.refresh()
        for (i, seed), outcome in self.ex.results():
            self.bar.update(1)
            if outcome.ok:
                self.report.ran += 1
                scores[i][seed] = float(outcome.value["metrics"]["final_eval_mean"])
            else:
                errors[i] = outcome.error
                self.report.failed[f"{algo} {json.dumps(settings[i], sort_keys=True)} seed {seed}"] = outcome.error
                self.write(f"{algo} {settings[i]} seed {seed} failed: {outcome.error}")
        rows = []
        for i, setting in enumerate(settings):
            values = [scores[i][s] for s in self.tune.seeds if s in scores[i]]
            complete = len(values) == len(self.tune.seeds) and i not in errors
            stats = interval(values) if values else {"n": 0, "mean": float("nan"), "std": float("nan"),
                                                     "ci_low": float("nan"), "ci_high": float("nan")}
            rows.append({"algo": algo, "stage": stage, "setting": dict(setting), "complete": complete,
                         "per_seed": values, **stats, "error": errors.get(i, "")})
        return rows


def run_tune(
    tune: TuneSpec,
    out: str | Path,
    executor: str = "local",
    workers: int = 2,
    ray_address: str | None = None,
    progress: bool = True,
    echo: Callable[[str], None] | None = None,
    threads: int | None = None,
) -> TuneReport:
    """Search each algorithm's grid (staged) or run an Optuna study over it; best setting per algorithm.

    The score of a setting is :meth:`TuneSpec.score` of its seeds' final evaluation returns on the eval
    domain (by default the lower end of the 95 % t-interval of their mean). ``threads``: cores each
    many-env run may use (None: the machine's cores shared among the ``workers``).
    """
    from tqdm import tqdm

    from dr_bench.experiments.executors import make_executor

    out = Path(out)
    settings = tune.settings()
    _check_folder(out, "tuning", settings, TUNE_FILE)
    if tune.search == "optuna":
        try:
            import optuna  # noqa: F401
        except ImportError:
            raise ValueError("--search optuna needs Optuna: pip install 'dr-bench[tune]'") from None
    report = TuneReport(out)
    executor_obj = make_executor(executor, workers, ray_address)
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
            from dr_bench.training import default_threads

            runner = _TuneRunner(tune, out, ex, report, bar, write, threads or default_threads(workers))
            for algo in tune.algos:
                stages = tune.stages_for(algo)
                if tune.search == "grid":
                    best: dict[str, Any] = {}
                    for index, stage in enumerate(stages):
                        names = list(stage)
                        candidates = [{**best, **dict(zip(names, combo))}
                                      for combo in itertools.product(*(stage[n] for n in names))]
                        rows = runner.evaluate(algo, index, candidates)
                        report.trials += rows
                        scored = [r for r in rows if r["complete"]]
                        if scored:
                            winner = max(scored, key=tune.score)
                            best = dict(winner["setting"])
                            write(f"{algo} stage {index + 1}/{len(stages)} ({', '.join(names)}): best {best} "
                                  f"-> {winner['mean']:.1f}")
                        save()
                else:
                    _optuna_search(tune, algo, stages, runner, report, workers, save)
                scored = [r for r in report.trials if r["algo"] == algo and r["complete"]]
                if scored:
                    report.best[algo] = max(scored, key=tune.score)
                save()
    finally:
        bar.close()
    report.files = _write_tune_tables(out, report, tune)
    save()
    return report


def _optuna_search(tune: TuneSpec, algo: str, stages: Sequence[Mapping[str, Sequence[Any]]], runner: _TuneRunner,
                   report: TuneReport, workers: int, save: Callable[[], None]) -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space: dict[str, list[Any]] = {}
    for stage in stages:
        for name, values in stage.items():
            space[name] = list(values)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=0))
    batch = max(1, workers // len(tune.seeds))  # trials at a time: enough runs to keep the workers busy
    done = 0
    while done < tune.trials:
        trials = [study.ask() for _ in range(min(batch, tune.trials - done))]
        settings = [{name: trial.suggest_categorical(name, values) for name, values in space.items()}
                    for trial in trials]
        rows = runner.evaluate(algo, done, settings)
        for trial, row in zip(trials, rows):
            row["trial"] = trial.number
            if row["complete"]:
                study.tell(trial, row["mean"])
            else:
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
        report.trials += rows
        done += len(trials)
        save()


def _write_tune_tables(out: Path, report: TuneReport, tune: TuneSpec) -> dict[str, Path]:
    columns = ("algo", "stage", "setting", "n", "mean", "std", "ci_low", "ci_high", "per_seed", "complete", "error")
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in report.trials:
        writer.writerow({**{k: _cell(row.get(k, "")) for k in columns}, "setting": json.dumps(row["setting"], sort_keys=True)})
    files = {"csv": atomic_write_text(out / "tune.csv", buffer.getvalue())}
    budget = f"{tune.timesteps:,} timesteps" if tune.timesteps else f"{tune.episodes:,} episodes"
    rule = {"lcb": "the lower end of the 95 % t-interval of the mean over seeds", "iqm": "the interquartile mean over seeds",
            "mean": "the mean over seeds"}[tune.select]
    lines = [f"Best setting per algorithm ({tune.search} search on {tune.backend}, {budget} per run, seeds "
             f"{list(tune.seeds)}; a run's score is its final return on the eval domain; the best setting has the "
             f"highest {rule}).", "",
             "| algo | eval domain | setting | selection score | mean ± std | 95 % interval | per seed |",
             "|---|---|---|---|---|---|---|"]
    for algo, row in report.best.items():
        lines.append(f"| {algo} | {tune.eval_domain_for(algo)} | {json.dumps(row['setting'], sort_keys=True)} | "
                     f"{_fmt(tune.score(row), 1)} | {_fmt(row['mean'], 1)} ± {_fmt(row['std'], 1)} | "
                     f"[{_fmt(row['ci_low'], 1)}, {_fmt(row['ci_high'], 1)}] | "
                     f"{', '.join(_fmt(v, 1) for v in row['per_seed'])} |")
    lines += ["", "Every setting:", "", "| algo | stage | setting | selection score | mean ± std | per seed |",
              "|---|---|---|---|---|---|"]
    for row in report.trials:
        if row["complete"]:
            lines.append(f"| {row['algo']} | {row['stage'] + 1} | {json.dumps(row['setting'], sort_keys=True)} | "
                         f"{_fmt(tune.score(row), 1)} | {_fmt(row['mean'], 1)} ± {_fmt(row['std'], 1)} | "
                         f"{', '.join(_fmt(v, 1) for v in row['per_seed'])} |")
    files["md"] = atomic_write_text(out / "tune.md", "\n".join(lines) + "\n")
    return files


__all__ = [
    "CONFIGS",
    "METHOD_GRIDS",
    "TUNE_GRIDS",
    "BenchmarkReport",
    "Calibration",
    "Grid",
    "RunKey",
    "TuneReport",
    "TuneSpec",
    "bench_pool",
    "execute_calibration",
    "execute_run",
    "read_domain_file",
    "run_benchmark",
    "run_tune",
    "summary_markdown",
    "write_reports",
]
