"""``dr-bench benchmark``, ``dr-bench quickstart`` and ``dr-bench tune``.

The options of a configuration object (:class:`~dr_bench.experiments.grid.Grid`,
:class:`~dr_bench.experiments.tune.TuneSpec`, :class:`~dr_bench.experiments.grid.DroidSetup`) come
from its fields: ``--eval-every`` is the field ``eval_every``, with the field's default and help
(:func:`add_fields`); a library error that names a field is reported with its option (:func:`build`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dr_bench.cli.common import (
    CLIError,
    add_many_env_arguments,
    flagged,
    many_env_config,
    parse_settings,
    parse_value,
    threads_arg,
)
from dr_bench.experiments.benchmark import BenchmarkReport, run_benchmark
from dr_bench.experiments.executors import EXECUTORS, ray_available
from dr_bench.experiments.grid import DEFAULT_CALIBRATION_SETTINGS, DroidSetup, Grid, check_names, check_seeds, engines
from dr_bench.experiments.quickstart import run_quickstart
from dr_bench.experiments.tune import TuneSpec, run_tune
from dr_bench.cli.perf import cmd_pool

QUICKSTART_OUT = "results/quickstart"
#: options made by hand: fields read from several options (or none)
GRID_BY_HAND = ("algo_config", "calibration")
TUNE_BY_HAND = ("stages", "algo_config", "calibration")
CALIBRATION_BY_HAND = ("seed", "settings")
CALIBRATION_PREFIX = "calib-"
POOL_FLAGS = {"runs": "--bench-runs", "timesteps": "--bench-timesteps", "rounds": "--bench-rounds",
              "workers": "--workers"}


# ------------------------------------------------------------------------------------ options from fields
def _flag(name: str, prefix: str = "") -> str:
    return "--" + prefix + name.replace("_", "-")


def _option_fields(cls: type, skip: Sequence[str]) -> list[tuple[dataclasses.Field, Any]]:
    """(field, its type) of each field of ``cls`` that is one option."""
    hints = typing.get_type_hints(cls)
    return [(f, hints[f.name]) for f in dataclasses.fields(cls) if f.name not in skip]


def _scalar(kind: Any) -> Any:
    """``int | None`` -> ``int``; other types as they are."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        return next(a for a in typing.get_args(kind) if a is not type(None))
    return kind


def add_fields(parser: argparse.ArgumentParser, cls: type, skip: Sequence[str] = (), prefix: str = "") -> None:
    """One option per field of ``cls``: its flag, default and help from the field (tuples: comma-separated;
    the fields of a ``one_of`` group: mutually exclusive options)."""
    groups: dict[str, Any] = {}
    for f, kind in _option_fields(cls, skip):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kwargs: dict[str, Any] = {"help": f.metadata["help"].replace("%", "%%")}
        if "choices" in f.metadata:
            kwargs["choices"] = f.metadata["choices"]
        if kind is bool:
            kwargs["action"] = "store_true"
        elif typing.get_origin(kind) is tuple:
            kwargs["default"] = ",".join(map(str, default))
        else:
            kwargs["default"] = default
            if _scalar(kind) is not str:
                kwargs["type"] = _scalar(kind)
        one_of = f.metadata.get("one_of")
        if one_of and one_of not in groups:
            groups[one_of] = parser.add_mutually_exclusive_group()
        (groups[one_of] if one_of else parser).add_argument(_flag(f.name, prefix), **kwargs)


def _items(text: str, flag: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise CLIError(f"{flag} needs at least one value")
    return items


def _seeds(text: str, flag: str = "--seeds") -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in _items(text, flag))
    except ValueError:
        raise CLIError(f"{flag} takes comma-separated integers, got {text!r}") from None


def fields_from_args(cls: type, args: argparse.Namespace, skip: Sequence[str] = (), prefix: str = "") -> dict[str, Any]:
    """The values of :func:`add_fields`' options, as ``cls`` takes them."""
    values = {}
    for f, kind in _option_fields(cls, skip):
        flag = _flag(f.name, prefix)
        value = getattr(args, flag[2:].replace("-", "_"))
        if typing.get_origin(kind) is tuple:
            if typing.get_args(kind)[0] is int:
                value = _seeds(value, flag)
            else:  # an empty list where the field's default is one
                value = tuple(_items(value, flag)) if value.strip() or f.default else ()
        values[f.name] = value
    return values


def build(cls: type, values: Mapping[str, Any], skip: Sequence[str] = (), prefix: str = "") -> Any:
    """``cls(**values)``; an error about a field names its option (``eval_every ...`` -> ``--eval-every ...``)."""
    try:
        return cls(**values)
    except ValueError as exc:
        raise CLIError(flagged(str(exc), {f.name: _flag(f.name, prefix) for f, _ in _option_fields(cls, skip)})) \
            from None


# ------------------------------------------------------------------------------------ the commands' options
def _add_executor(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=2, help="runs at a time (local pool) or Ray CPUs (local Ray)")
    p.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="local: a process pool on this machine; ray: each run a Ray task")
    p.add_argument("--ray-address", help="an existing Ray cluster (default: start a local Ray for the run)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_calibration(p: argparse.ArgumentParser) -> None:
    add_fields(p, DroidSetup, skip=CALIBRATION_BY_HAND, prefix=CALIBRATION_PREFIX)
    p.add_argument("--calib-set", action="append", default=[], metavar="KEY=VALUE",
                   help="calibration setting (iterations, step, lr, transitions, ...; repeatable; default lr=0.5)")


def _calibration(args: argparse.Namespace) -> DroidSetup:
    settings = {**DEFAULT_CALIBRATION_SETTINGS, **parse_settings(args.calib_set, "--calib-set")}
    values = fields_from_args(DroidSetup, args, skip=CALIBRATION_BY_HAND, prefix=CALIBRATION_PREFIX)
    return build(DroidSetup, {**values, "settings": settings}, CALIBRATION_BY_HAND, CALIBRATION_PREFIX)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("benchmark", help="configurations x engines x algorithms x seeds, evaluated on the target domain")
    add_fields(p, Grid, skip=GRID_BY_HAND)
    p.add_argument("--rerun", action="store_true",
                   help="one Rerun recording per run: its final evaluation episodes in runs/<run>/eval.rrd")
    p.add_argument("--tuned-in", action="append", default=[], metavar="TUNE_DIR",
                   help="a dr-bench tune folder whose best settings this grid runs (repeatable): checked against the "
                        "grid's, and the summary says whether the grid's seeds were held out from it")
    p.add_argument("--droid-params", action="append", default=[], metavar="BACKEND=FILE",
                   help="use these parameters (dr-bench calibrate's output) for droid on BACKEND instead of calibrating")
    _add_calibration(p)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="hyperparameter override for every algorithm of --algos (repeatable)")
    _add_executor(p)
    add_many_env_arguments(p)
    p.add_argument("--out", help="results folder (re-running the same command runs only missing or failed runs)")
    p.add_argument("--bench-pool", action="store_true",
                   help="measure instead: N equal short runs on the local pool and one after another")
    p.add_argument("--bench-runs", type=int, default=4)
    p.add_argument("--bench-timesteps", type=int, default=4000)
    p.add_argument("--bench-rounds", type=int, default=3, help="pool and sequential alternate this many times; median ratio")
    p.add_argument("--bench-out", default="results/pool_speed.json")
    p.set_defaults(func=cmd_benchmark)

    p = sub.add_parser("quickstart", help="a few minutes on 2 cores: DROID's calibration and the gap diagnosis of the "
                                          "seed report's gap, with their uncertainty, and the committed benchmark's table")
    p.add_argument("--out", default=QUICKSTART_OUT, help="folder for the data, reports and quickstart.md")
    p.add_argument("--seeds", default="0,1,2", help="data seeds of the calibration (its spread over them)")
    p.add_argument("--backends", default="mujoco,pybullet", help="engines calibrated, comma-separated")
    p.add_argument("--no-diagnosis", action="store_true", help="leave out the gap diagnosis")
    p.add_argument("--quiet", action="store_true", help="print only where the results went")
    p.set_defaults(func=cmd_quickstart)

    p = sub.add_parser("tune", help="the seed report's hyperparameter grids (staged) or an Optuna search")
    add_fields(p, TuneSpec, skip=TUNE_BY_HAND)
    p.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="search this instead of the built-in grids (repeatable; one stage; phi and eta allowed)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="fixed hyperparameter for every setting searched (repeatable), e.g. the learning rate a "
                        "previous tuning chose")
    _add_calibration(p)
    _add_executor(p)
    add_many_env_arguments(p)
    p.add_argument("--out", required=True, help="results folder (re-running resumes)")
    p.set_defaults(func=cmd_tune)


# ------------------------------------------------------------------------------------ the commands
def _echo(text: str) -> None:
    print(text, flush=True)


def _check_executor(args: argparse.Namespace) -> None:
    if args.workers < 1:
        raise CLIError(f"--workers must be a positive integer, got {args.workers}")
    if args.ray_address and args.executor != "ray":
        raise CLIError("--ray-address needs --executor ray")
    if args.executor == "ray" and not ray_available():
        raise CLIError("--executor ray needs Ray: pip install 'dr-bench[ray]'")


def _pairs(pairs: list[str], flag: str) -> dict[str, str]:
    result = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key or not value:
            raise CLIError(f"{flag} takes NAME=VALUE, got {pair!r}")
        result[key] = value
    return result


def _algo_configs(algos: Sequence[str], overrides: dict[str, Any], args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Each algorithm's hyperparameter overrides, with --n-envs and --preset applied where they fit."""
    configs = {}
    for algo in algos:
        config = many_env_config(algo, overrides, args.n_envs, args.preset)
        if config:
            configs[algo] = config
    return configs


def _report_failures(failed: dict[str, str]) -> None:
    if failed:
        print(f"{len(failed)} failed (re-run the same command to retry them):", file=sys.stderr)
        for name, error in failed.items():
            print(f"  {name}: {error}", file=sys.stderr)
        raise SystemExit(1)


def _print_report(report: BenchmarkReport) -> None:
    md = report.files.get("summary_md")
    if md is not None and Path(md).is_file():
        print(Path(md).read_text(), end="")
    print(f"{len(report.ran)} runs ran, {len(report.skipped)} were complete already, {len(report.failed)} failed "
          f"({report.wall_seconds:.0f} s); wrote {report.out}: "
          + ", ".join(Path(p).name for p in report.files.values()))


def cmd_benchmark(args: argparse.Namespace) -> None:
    _check_executor(args)
    if args.bench_pool:
        if args.executor != "local":
            raise CLIError("--bench-pool measures the local pool; leave out --executor ray")
        args.runs, args.timesteps, args.rounds, args.out = (args.bench_runs, args.bench_timesteps, args.bench_rounds,
                                                            args.bench_out)
        args.algo = _items(args.algos, "--algos")[0]
        return cmd_pool(args, old="dr-bench benchmark --bench-pool", flags=POOL_FLAGS)
    if not args.out:
        raise CLIError("--out DIR is required")
    values = fields_from_args(Grid, args, skip=GRID_BY_HAND)
    algo_config = _algo_configs(values["algos"], parse_settings(args.set), args)
    grid = build(Grid, {**values, "algo_config": algo_config, "calibration": _calibration(args)}, GRID_BY_HAND)
    droid_params = _pairs(args.droid_params, "--droid-params")
    try:
        report = run_benchmark(grid, args.out, executor=args.executor, workers=args.workers,
                               ray_address=args.ray_address, progress=not args.quiet, droid_params=droid_params,
                               rerun=args.rerun, threads=threads_arg(args.threads), tuned_in=args.tuned_in)
    except ValueError as exc:
        raise CLIError(flagged(str(exc), {"droid_params": "--droid-params", "tuned_in": "--tuned-in"})) from None
    _print_report(report)
    _report_failures(report.failed)


def cmd_quickstart(args: argparse.Namespace) -> None:
    seeds = _seeds(args.seeds)
    backends = tuple(_items(args.backends, "--backends"))
    try:
        check_seeds(seeds)
        check_names("backend", backends, engines())
        run_quickstart(args.out, backends, seeds, diagnosis=not args.no_diagnosis,
                       echo=(lambda _: None) if args.quiet else _echo)
    except ValueError as exc:
        raise CLIError(flagged(str(exc), {"seeds": "--seeds", "unknown": "--backends", "a": "--backends"})) from None
    print(f"wrote {args.out}: quickstart.md, quickstart.json" + ("" if args.no_diagnosis else ", diagnosis.json"))


def _stages(params: list[str]) -> tuple[dict[str, tuple[Any, ...]], ...] | None:
    """--param NAME=V1,V2,... (repeatable): one stage of those values, or None for the built-in grids."""
    if not params:
        return None
    return ({name: tuple(parse_value(v) for v in _items(text, f"--param {name}"))
             for name, text in _pairs(params, "--param").items()},)


def cmd_tune(args: argparse.Namespace) -> None:
    _check_executor(args)
    stages = _stages(args.param)
    values = fields_from_args(TuneSpec, args, skip=TUNE_BY_HAND)
    tune = build(TuneSpec, {**values, "stages": stages, "calibration": _calibration(args),
                            "algo_config": _algo_configs(values["algos"], parse_settings(args.set), args)},
                 TUNE_BY_HAND)
    try:
        report = run_tune(tune, args.out, executor=args.executor, workers=args.workers, ray_address=args.ray_address,
                          progress=not args.quiet, threads=threads_arg(args.threads))
    except ValueError as exc:
        raise CLIError(flagged(str(exc), {"search": "--search"})) from None
    print(Path(report.files["md"]).read_text(), end="")
    print(f"{report.ran} runs ran; wrote {args.out}: tune.csv, tune.md, tune.json")
    _report_failures(report.failed)
