"""``dr-bench perf WHAT``: every speed and memory measurement of the kit, each timed in interleaved rounds
with medians (:mod:`dr_bench.perf.timer`); each writes its JSON under results/ and prints its ratios."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from dr_bench.cli import command_paths
from dr_bench.cli.common import domain_arg, flagged, report_ratios_and_write, threads_arg
from dr_bench.cli.options import RESULTS_DIR, CLIError
from dr_bench.io import atomic_write_json, check_output_file
from dr_bench.perf.agent_speed import run_agent_benchmark
from dr_bench.perf.calibration_speed import RATIO_TARGET, bench_transitions, replay_speed
from dr_bench.perf.diagnosis_speed import GOALS, run_bench
from dr_bench.perf.engine_speed import run_engine_benchmark
from dr_bench.perf.pool_speed import bench_pool
from dr_bench.perf.recording_speed import benchmark_overhead
from dr_bench.perf.startup_speed import run_cli_benchmark
from dr_bench.perf.vector_speed import run_vector_benchmark
from dr_bench.transitions.npz import read_transitions


def _table(title: str, rates: dict[str, float], width: int = 40) -> None:
    print(f"{'candidate':{width}s} {title:>14s}")
    for label, rate in rates.items():
        print(f"{label:{width}s} {rate:14,.0f}")


def cmd_engines(args: argparse.Namespace) -> None:
    if args.steps < 100 or args.repeats < 1:
        raise CLIError("--steps must be >= 100 and --repeats >= 1")
    result = run_engine_benchmark(env_steps=args.steps, repeats=args.repeats)
    result = {"command": args.command_line, **result}
    _table("env steps/s", result["env_steps_per_s"])
    _table("physics steps/s", result["physics_steps_per_s"])
    report_ratios_and_write(result, RESULTS_DIR / "backends.json", args.out)


def cmd_agents(args: argparse.Namespace) -> None:
    if args.timesteps < 512 or args.repeats < 1:
        raise CLIError(f"--timesteps must be >= 512 (one PPO rollout) and --repeats >= 1, got {args.timesteps}, "
                       f"{args.repeats}")
    result = run_agent_benchmark(timesteps=args.timesteps, repeats=args.repeats)
    result = {"command": args.command_line, **result}
    print(f"{'candidate':32s} {'steps/CPU s':>12s} {'steps/wall s':>13s}")
    for label, rate in result["train_steps_per_cpu_s"].items():
        print(f"{label:32s} {rate:12,.0f} {result['train_steps_per_wall_s'][label]:13,.0f}")
    report_ratios_and_write(result, RESULTS_DIR / "agents_speed.json", args.out)


def cmd_vector(args: argparse.Namespace) -> None:
    try:
        ns = tuple(int(v) for v in args.n_envs.split(","))
    except ValueError:
        raise CLIError(f"--n-envs takes comma-separated integers, got {args.n_envs!r}") from None
    counts = (args.env_steps, args.ppo_timesteps, args.zoo_timesteps, args.repeats)
    if any(n < 1 for n in ns) or any(c < 1 for c in counts):
        raise CLIError("--n-envs, --env-steps, --ppo-timesteps, --zoo-timesteps and --repeats must be >= 1")
    result = run_vector_benchmark(ns, args.env_steps, args.ppo_timesteps, args.zoo_timesteps, args.repeats,
                                  threads_arg(args.threads), with_processes=not args.no_processes)
    result = {"command": args.command_line, **result}
    _table("env steps/s", result["env_steps_per_s"])
    _table("train steps/s", result["train_steps_per_s"])
    report_ratios_and_write(result, RESULTS_DIR / "vector_speed.json", args.out)


def cmd_recording(args: argparse.Namespace) -> None:
    if args.repeats < 1:
        raise CLIError(f"--repeats must be >= 1, got {args.repeats}")
    if args.episodes < 1:
        raise CLIError(f"--episodes must be >= 1, got {args.episodes}")
    if not Path(args.model).is_file():
        raise CLIError(f"model {args.model} does not exist")
    with tempfile.TemporaryDirectory(prefix="dr-bench-bench-") as work:
        result = benchmark_overhead(args.model, args.backend, domain_arg(args.domain), args.episodes,
                                    args.repeats, args.seed, workdir=work)
    result["command"] = args.command_line
    out = Path(args.out or RESULTS_DIR / "recording.json")
    atomic_write_json(out, result)
    print(f"{args.episodes} episodes ({result['steps_per_evaluation']} steps), medians of {args.repeats}: "
          f"wall {result['seconds_without_rerun']:.3f} s without --rerun, {result['seconds_with_rerun']:.3f} s with "
          f"(ratio {result['ratio']:.3f}); CPU {result['cpu_seconds_without_rerun']:.3f} s against "
          f"{result['cpu_seconds_with_rerun']:.3f} s (ratio {result['cpu_ratio']:.3f}); recording "
          f"{result['bytes_per_1000_steps'] / 1e6:.2f} MB per 1,000 steps; wrote {out}")


def cmd_pool(args: argparse.Namespace) -> None:
    flags = {"runs": "--runs", "timesteps": "--timesteps", "rounds": "--rounds", "workers": "--workers"}
    for name in ("runs", "timesteps", "rounds", "workers"):
        if getattr(args, name) < 1:
            raise CLIError(f"{flags[name]} must be a positive integer, got {getattr(args, name)}")
    try:
        bench_pool(args.runs, args.timesteps, algo=args.algo, workers=args.workers, rounds=args.rounds, out=args.out,
                   echo=lambda text: print(text, flush=True), progress=not args.quiet)
    except ValueError as exc:
        raise CLIError(flagged(exc, flags)) from None
    print(f"wrote {args.out}")


def cmd_calibration(args: argparse.Namespace) -> None:
    if args.repeats < 1 or args.transitions < 10:
        raise CLIError("--repeats must be >= 1 and --transitions >= 10")
    if args.threads is not None and args.threads < 1:
        raise CLIError("--threads must be >= 1")
    if args.real is not None:
        real, source = read_transitions(args.real), str(args.real)
    else:
        real = bench_transitions(args.transitions)
        source = f"collected: target domain, smooth policy, seed 0, first {len(real)} transitions"
    result = replay_speed(real, backend=args.backend, repeats=args.repeats, threads=args.threads)
    result["data"] = source
    result["command"] = args.command_line
    rates = result["steps_per_s"]
    print(f"replay on {args.backend}, {result['candidates']} candidates x {result['transitions']} transitions "
          f"per round, {args.repeats} rounds (medians): batched {rates['batched']:,.0f} physics steps/s, "
          f"plain loop {rates['loop']:,.0f}; ratio {result['ratio']:.2f} (target >= {RATIO_TARGET}: "
          f"{'met' if result['ratio'] >= RATIO_TARGET else 'NOT met'}); max |batched - loop| "
          f"{result['max_abs_difference']:.1e}; load average {result['load_average_1min']['before']:.1f} on "
          f"{result['cpu_count']} CPUs")
    out = Path(args.out or RESULTS_DIR / "calibration_speed.json")
    atomic_write_json(out, result)
    print(f"wrote {out}")


def cmd_diagnosis(args: argparse.Namespace) -> None:
    if args.transitions < 500:
        raise CLIError(f"--transitions must be >= 500, got {args.transitions}")
    result = run_bench(args.transitions, args.backend, args.seed)
    result = {"command": args.command_line, **result}
    for run in result["runs"]:
        t = run["timing"]
        print(f"{run['transitions']} transitions, {args.backend}, {run['case']}: {t['total_s']:.1f} s (simulation "
              f"{t['simulation_s']:.1f} s, fitting {t['fitting_s']:.1f} s), {run['sets_fitted']} effect sets; verdict "
              f"{run['verdict']['status']} {'+'.join(run['verdict']['effects'])}")
    print(f"peak RSS {result['peak_rss_mib']:.0f} MiB; goals: <= {GOALS['total_s_max']} s "
          f"{'met' if result['met']['time'] else 'NOT met'}, < {GOALS['peak_rss_mib_max'] // 1024} GiB "
          f"{'met' if result['met']['memory'] else 'NOT met'} (load average at start "
          f"{result['load_average'][0]:.1f}, MuJoCo {result['mujoco_physics_steps_per_s_single_thread']:,.0f} steps/s)")
    atomic_write_json(args.out, result)
    print(f"wrote {args.out}")


def cmd_cli(args: argparse.Namespace) -> None:
    if args.repeats < 1:
        raise CLIError(f"--repeats must be >= 1, got {args.repeats}")
    out = check_output_file(args.out, "--out")
    result = run_cli_benchmark(command_paths(), args.repeats, progress=not args.quiet)
    result = {"command": args.command_line, **result}
    print(f"{'dr-bench ...':36s} {'CPU s':>7s} {'wall s':>7s}  heavy imports")
    for label, cpu in result["cpu_seconds"].items():
        heavy = ", ".join(result["heavy_imports"][label]) or "none"
        print(f"{label:36s} {cpu:7.3f} {result['wall_seconds'][label]:7.3f}  {heavy}"
              + ("" if result["met"][label] else "  (goal NOT met)"))
    goals = result["goals"]
    print(f"goals: --help and every CMD --help <= {goals['help_cpu_s_max']} s CPU, --version <= "
          f"{goals['version_cpu_s_max']} s: {'met' if result['all_met'] else 'NOT met'} (slowest: "
          f"{result['slowest']}, {result['cpu_seconds'][result['slowest']]:.3f} s)")
    atomic_write_json(out, result)
    print(f"wrote {out}")
