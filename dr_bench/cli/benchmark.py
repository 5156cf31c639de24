"""``dr-bench benchmark``, ``dr-bench quickstart`` and ``dr-bench tune``.

The options of a configuration object (:class:`~dr_bench.experiments.grid.Grid`,
:class:`~dr_bench.experiments.tune_spec.TuneSpec`, :class:`~dr_bench.experiments.grid.DroidSetup`) come
from its fields: ``--eval-every`` is the field ``eval_every``, with the field's default and help
(:func:`dr_bench.cli.fields.add_fields`); a library error that names a field is reported with its
option (:func:`dr_bench.cli.common.build`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dr_bench.cli.common import build, fields_from_args, flagged, items, many_env_config, seeds_arg, threads_arg
from dr_bench.cli.options import CLIError, parse_settings, parse_value
from dr_bench.cli.parsers.benchmark import CALIBRATION_BY_HAND, CALIBRATION_PREFIX, GRID_BY_HAND, TUNE_BY_HAND
from dr_bench.experiments.benchmark import BenchmarkReport, run_benchmark
from dr_bench.experiments.executors import ray_available
from dr_bench.experiments.grid import DEFAULT_CALIBRATION_SETTINGS, DroidSetup, Grid, check_names, check_seeds, engines
from dr_bench.experiments.quickstart import run_quickstart
from dr_bench.experiments.tune import run_tune
from dr_bench.experiments.tune_spec import TuneSpec



def _calibration(args: argparse.Namespace) -> DroidSetup:
    settings = {**DEFAULT_CALIBRATION_SETTINGS, **parse_settings(args.calib_set, "--calib-set")}
    values = fields_from_args(DroidSetup, args, skip=CALIBRATION_BY_HAND, prefix=CALIBRATION_PREFIX)
    return build(DroidSetup, {**values, "settings": settings}, CALIBRATION_BY_HAND, CALIBRATION_PREFIX)


# ------------------------------------------------------------------------------------ the commands
def _echo(text: str) -> None:
    print(text, flush=True)


def _check_executor(args: argparse.Namespace) -> None:
    if args.workers < 1:
        raise CLIError(f"--workers must be a positive integer, got {args.workers}")
    if args.ray_address and args.executor != "ray":
        raise CLIError("--ray-address needs --executor ray")
    if args.ray_insecure and not args.ray_address:
        raise CLIError("--ray-insecure needs --ray-address (a local Ray is started with token authentication)")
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
    if not args.out:
        raise CLIError("--out DIR is required")
    values = fields_from_args(Grid, args, skip=GRID_BY_HAND)
    algo_config = _algo_configs(values["algos"], parse_settings(args.set), args)
    grid = build(Grid, {**values, "algo_config": algo_config, "calibration": _calibration(args)}, GRID_BY_HAND)
    droid_params = _pairs(args.droid_params, "--droid-params")
    try:
        report = run_benchmark(grid, args.out, executor=args.executor, workers=args.workers,
                               ray_address=args.ray_address, ray_insecure=args.ray_insecure,
                               progress=not args.quiet, droid_params=droid_params,
                               rerun=args.rerun, threads=threads_arg(args.threads), tuned_in=args.tuned_in)
    except ValueError as exc:
        raise CLIError(flagged(exc, {"droid_params": "--droid-params", "tuned_in": "--tuned-in"})) from None
    _print_report(report)
    _report_failures(report.failed)


def cmd_quickstart(args: argparse.Namespace) -> None:
    seeds = seeds_arg(args.seeds)
    backends = tuple(items(args.backends, "--backends"))
    for flag_name, check in (("--seeds", lambda: check_seeds(seeds)),
                             ("--backends", lambda: check_names("backend", backends, engines()))):
        try:
            check()
        except ValueError as exc:
            raise CLIError(f"{flag_name}: {exc}") from None
    try:
        run_quickstart(args.out, backends, seeds, diagnosis=not args.no_diagnosis,
                       echo=(lambda _: None) if args.quiet else _echo)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(f"wrote {args.out}: quickstart.md, quickstart.json" + ("" if args.no_diagnosis else ", diagnosis.json"))


def _stages(params: list[str]) -> tuple[dict[str, tuple[Any, ...]], ...] | None:
    """--param NAME=V1,V2,... (repeatable): one stage of those values, or None for the built-in grids."""
    if not params:
        return None
    return ({name: tuple(parse_value(v) for v in items(text, f"--param {name}"))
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
                          ray_insecure=args.ray_insecure, progress=not args.quiet, threads=threads_arg(args.threads))
    except ValueError as exc:
        raise CLIError(flagged(exc, {"search": "--search"})) from None
    print(Path(report.files["md"]).read_text(), end="")
    print(f"{report.ran} runs ran; wrote {args.out}: tune.csv, tune.md, tune.json")
    _report_failures(report.failed)
