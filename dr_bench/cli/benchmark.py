"""``dr-bench benchmark``, ``dr-bench quickstart`` and ``dr-bench tune``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from dr_bench.cli.common import (
    CLIError,
    add_many_env_arguments,
    many_env_config,
    parse_settings,
    parse_value,
    threads_arg,
)

QUICKSTART_OUT = "results/quickstart"
QUICKSTART_TIMESTEPS = 30_000


def _list(text: str, flag: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise CLIError(f"{flag} needs at least one value")
    return items


def _seeds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in _list(text, "--seeds"))
    except ValueError:
        raise CLIError(f"--seeds takes comma-separated integers, got {text!r}") from None


def _pairs(pairs: list[str], flag: str) -> dict[str, str]:
    result = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key or not value:
            raise CLIError(f"{flag} takes NAME=VALUE, got {pair!r}")
        result[key] = value
    return result


def _add_budget(p: argparse.ArgumentParser, required: bool) -> None:
    budget = p.add_mutually_exclusive_group(required=False)
    budget.add_argument("--timesteps", type=int, help="budget per run: total env steps")
    budget.add_argument("--episodes", type=int, help="budget per run: total training episodes")


def _add_executor(p: argparse.ArgumentParser) -> None:
    from dr_bench.experiments.executors import EXECUTORS

    p.add_argument("--workers", type=int, default=2, help="runs at a time (local pool) or Ray CPUs (local Ray)")
    p.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="local: a process pool on this machine; ray: each run a Ray task")
    p.add_argument("--ray-address", help="an existing Ray cluster (default: start a local Ray for the run)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_calibration(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calib-method", default="droid", help="DROID's calibration method: droid or cmaes")
    p.add_argument("--calib-mode", default="replay", help="replay or rollout")
    p.add_argument("--calib-policy", default="smooth", help="policy collecting the target data: random, smooth, MODEL")
    p.add_argument("--calib-episodes", type=int, default=100, help="episodes of target-domain data")
    p.add_argument("--calib-set", action="append", default=[], metavar="KEY=VALUE",
                   help="calibration setting (iterations, step, lr, transitions, ...; repeatable; default lr=0.5)")


def _calibration(args: argparse.Namespace) -> Any:
    from dr_bench.experiments.benchmark import DEFAULT_CALIBRATION_SETTINGS, Calibration

    settings = {**DEFAULT_CALIBRATION_SETTINGS, **parse_settings(args.calib_set, "--calib-set")}
    return Calibration(method=args.calib_method, mode=args.calib_mode, policy=args.calib_policy,
                       episodes=args.calib_episodes, settings=settings)


def register(sub: argparse._SubParsersAction) -> None:
    from dr_bench.experiments.benchmark import CONFIGS

    p = sub.add_parser("benchmark", help="configurations x engines x algorithms x seeds, evaluated on the target domain")
    p.add_argument("--configs", default=",".join(CONFIGS), help=f"comma-separated, of {', '.join(CONFIGS)}")
    p.add_argument("--backends", default="mujoco,pybullet")
    p.add_argument("--algos", default="ppo", help="comma-separated, of reinforce, a2c, ppo")
    p.add_argument("--seeds", default="0,1,2")
    _add_budget(p, required=True)
    p.add_argument("--eval-every", type=int, default=100, help="training episodes between evaluations (K)")
    p.add_argument("--eval-episodes", type=int, default=50, help="deterministic episodes per evaluation (E)")
    p.add_argument("--cross-episodes", type=int, help="episodes on the other engine's target (default: E)")
    p.add_argument("--final-episodes", type=int, help="episodes of each run's last point, after training (default: E)")
    p.add_argument("--phi", type=float, default=0.5, help="UDR's spread, in (0, 1)")
    p.add_argument("--droid-udr", action="store_true", help="droid: also randomize (UDR, --phi) around DROID's masses")
    p.add_argument("--rerun", action="store_true",
                   help="one Rerun recording per run: its final evaluation episodes in runs/<run>/eval.rrd")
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

    p = sub.add_parser("quickstart", help="a small benchmark on both engines (about 10 minutes on 2 cores) "
                                          "and the diagnosis of the seed report's gap")
    p.add_argument("--out", default=QUICKSTART_OUT)
    p.add_argument("--timesteps", type=int, default=QUICKSTART_TIMESTEPS, help="PPO budget per run")
    p.add_argument("--seeds", default="0")
    p.add_argument("--no-diagnosis", action="store_true")
    add_many_env_arguments(p)
    _add_executor(p)
    p.set_defaults(func=cmd_quickstart)

    p = sub.add_parser("tune", help="the seed report's hyperparameter grids (staged) or an Optuna search")
    p.add_argument("--algos", default="a2c", help="comma-separated; each gets its own grid (dr_bench.experiments.benchmark.TUNE_GRIDS)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="search this instead of the built-in grids (repeatable; one stage; phi and eta allowed)")
    p.add_argument("--methods", default="", help="also search UDR's phi and/or DROID's eta: udr, droid, udr,droid")
    p.add_argument("--search", default="grid", choices=("grid", "optuna"))
    p.add_argument("--trials", type=int, default=20, help="optuna: trials per algorithm")
    p.add_argument("--backend", default="mujoco")
    p.add_argument("--seeds", default="0,1,2")
    _add_budget(p, required=True)
    p.add_argument("--eval-every", type=int, default=100)
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--train-domain", default="source")
    p.add_argument("--eval-domain", help="default: target when phi or eta is searched, else source")
    _add_calibration(p)
    _add_executor(p)
    p.add_argument("--select", default="lcb", choices=("lcb", "iqm", "mean"),
                   help="how the best setting is chosen from its seeds' returns: lcb (lower end of the 95 %% "
                        "t-interval), iqm (interquartile mean) or mean")
    p.add_argument("--final-episodes", type=int, help="episodes of each run's last point (default: --eval-episodes)")
    add_many_env_arguments(p)
    p.add_argument("--out", required=True, help="results folder (re-running resumes)")
    p.set_defaults(func=cmd_tune)


def _echo(text: str) -> None:
    print(text, flush=True)


def _check_executor(args: argparse.Namespace) -> None:
    from dr_bench.experiments.executors import ray_available

    if args.workers < 1:
        raise CLIError(f"--workers must be a positive integer, got {args.workers}")
    if args.ray_address and args.executor != "ray":
        raise CLIError("--ray-address needs --executor ray")
    if args.executor == "ray" and not ray_available():
        raise CLIError("--executor ray needs Ray: pip install 'dr-bench[ray]'")


def _report_failures(failed: dict[str, str]) -> None:
    if failed:
        print(f"{len(failed)} failed (re-run the same command to retry them):", file=sys.stderr)
        for name, error in failed.items():
            print(f"  {name}: {error}", file=sys.stderr)
        raise SystemExit(1)


def cmd_benchmark(args: argparse.Namespace) -> None:
    from dr_bench.experiments.benchmark import Grid, bench_pool, run_benchmark

    _check_executor(args)
    if args.bench_pool:
        if args.executor != "local":
            raise CLIError("--bench-pool measures the local pool; leave out --executor ray")
        bench_pool(args.bench_runs, args.bench_timesteps, algo=_list(args.algos, "--algos")[0], workers=args.workers,
                   rounds=args.bench_rounds, out=args.bench_out, echo=_echo)
        print(f"wrote {args.bench_out}")
        return
    if not args.out:
        raise CLIError("--out DIR is required")
    algos = tuple(_list(args.algos, "--algos"))
    overrides = parse_settings(args.set)
    algo_config = _algo_configs(algos, overrides, args)
    grid = Grid(configs=tuple(_list(args.configs, "--configs")), backends=tuple(_list(args.backends, "--backends")),
                algos=algos, seeds=_seeds(args.seeds), timesteps=args.timesteps, episodes=args.episodes,
                eval_every=args.eval_every, eval_episodes=args.eval_episodes, phi=args.phi, droid_udr=args.droid_udr,
                algo_config=algo_config,
                calibration=_calibration(args), cross_episodes=args.cross_episodes,
                final_episodes=args.final_episodes)
    droid_params = _pairs(args.droid_params, "--droid-params")
    report = run_benchmark(grid, args.out, executor=args.executor, workers=args.workers,
                           ray_address=args.ray_address, progress=not args.quiet, droid_params=droid_params,
                           rerun=args.rerun, threads=threads_arg(args.threads))
    _print_report(report)
    _report_failures(report.failed)


def _algo_configs(algos: tuple[str, ...], overrides: dict[str, Any], args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Each algorithm's hyperparameter overrides, with --n-envs and --preset applied where they fit."""
    configs = {}
    for algo in algos:
        config = many_env_config(algo, overrides, args.n_envs, args.preset)
        if config:
            configs[algo] = config
    return configs


def _print_report(report: Any) -> None:
    md = report.files.get("summary_md")
    if md is not None and Path(md).is_file():
        print(Path(md).read_text(), end="")
    print(f"{len(report.ran)} runs ran, {len(report.skipped)} were complete already, {len(report.failed)} failed "
          f"({report.wall_seconds:.0f} s); wrote {report.out}: "
          + ", ".join(Path(p).name for p in report.files.values()))


def cmd_quickstart(args: argparse.Namespace) -> None:
    from dr_bench.experiments.benchmark import CONFIGS, Grid, run_benchmark

    _check_executor(args)
    grid = Grid(configs=CONFIGS, backends=("mujoco", "pybullet"), algos=("ppo",), seeds=_seeds(args.seeds),
                timesteps=args.timesteps, eval_every=100, eval_episodes=10,
                algo_config=_algo_configs(("ppo",), {}, args))
    print(f"quickstart: PPO, {args.timesteps:,} timesteps per run, {len(grid.runs())} runs "
          f"(lower, upper, udr, droid on MuJoCo and PyBullet), evaluated on the target domain; results in {args.out}",
          flush=True)
    report = run_benchmark(grid, args.out, executor=args.executor, workers=args.workers,
                           ray_address=args.ray_address, progress=not args.quiet, threads=threads_arg(args.threads))
    _print_report(report)
    if not args.no_diagnosis:
        _quickstart_diagnosis(Path(args.out))
    _report_failures(report.failed)


def _quickstart_diagnosis(out: Path) -> None:
    """The seed report's gap: real = target domain, simulator = source domain (MuJoCo)."""
    try:
        from dr_bench.diagnosis import diagnose
    except ImportError:
        print("gap diagnosis: not available in this version (dr_bench.diagnosis.diagnose is missing)")
        return
    from dr_bench.rollout.collection import collect
    from dr_bench.io import atomic_write_json
    from dr_bench.rollout.transitions import read_transitions, write_transitions

    data = out / "diagnosis_real.npz"
    if data.is_file():
        real = read_transitions(data)
    else:  # about 6,000 transitions of the smooth random policy in MuJoCo's target domain
        real = write_transitions(data, collect("mujoco", "target", policy="smooth", episodes=400, seed=0))
    report = diagnose(real, "mujoco", "source")
    atomic_write_json(out / "diagnosis.json", report)
    print(f"gap diagnosis (real = target domain, simulator = source domain, MuJoCo): "
          f"{_verdict_text(report.get('verdict'))}; wrote {out / 'diagnosis.json'}")


def _verdict_text(verdict: Any) -> str:
    if not isinstance(verdict, dict):
        return str(verdict)
    text = str(verdict.get("status", "?"))
    params = verdict.get("params") or {}
    if verdict.get("effects"):
        values = []
        for name in verdict["effects"]:
            value = params.get(name)
            if isinstance(value, dict) and len(value) == 1:
                value = next(iter(value.values()))
            values.append(f"{name} = {value:.3f}" if isinstance(value, (int, float)) else str(name))
        text += " by " + ", ".join(values)
    if isinstance(verdict.get("explained"), (int, float)):
        text += f" ({100 * verdict['explained']:.0f} % of the gap explained)"
    if verdict.get("reason"):
        text += f" - {verdict['reason']}"
    return text


def _values(text: str, name: str) -> tuple[Any, ...]:
    return tuple(parse_value(v) for v in _list(text, f"--param {name}"))


def cmd_tune(args: argparse.Namespace) -> None:
    from dr_bench.experiments.benchmark import TuneSpec, run_tune

    _check_executor(args)
    stages = None
    if args.param:
        stages = ({name: _values(text, name) for name, text in _pairs(args.param, "--param").items()},)
    methods = tuple(_list(args.methods, "--methods")) if args.methods.strip() else ()
    tune = TuneSpec(algos=tuple(_list(args.algos, "--algos")), stages=stages, methods=methods, search=args.search,
                    trials=args.trials, backend=args.backend, seeds=_seeds(args.seeds), timesteps=args.timesteps,
                    episodes=args.episodes, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                    train_domain=args.train_domain, eval_domain=args.eval_domain, calibration=_calibration(args),
                    algo_config=_algo_configs(tuple(_list(args.algos, "--algos")), {}, args), select=args.select,
                    final_episodes=args.final_episodes)
    report = run_tune(tune, args.out, executor=args.executor, workers=args.workers, ray_address=args.ray_address,
                      progress=not args.quiet, threads=threads_arg(args.threads))
    print(Path(report.files["md"]).read_text(), end="")
    print(f"{report.ran} runs ran; wrote {args.out}: tune.csv, tune.md, tune.json")
    _report_failures(report.failed)
