"""``dr-bench calibrate``: identify domain parameters from real transitions (DROID or CMA-ES)."""

from __future__ import annotations

import argparse
from pathlib import Path

from backends.base import BACKENDS
from dr_bench.calibration import METHODS, MODES, CalibrationSettings, calibrate
from dr_bench.calibration.settings import DROID_RESULTS
from dr_bench.cli.common import CLIError, add_backend_option, backend_options_arg, domain_arg, output_file
from dr_bench.domain.parameters import MASS_PARAMETERS
from dr_bench.cli.perf import cmd_calibration
from dr_bench.io import atomic_write_json
from dr_bench.provenance import PROVENANCE_KEY, provenance
from dr_bench.rollout.collection import BUILTIN_POLICIES
from dr_bench.rollout.datasets import load_transitions

DEFAULT_PARAMETERS = ",".join(MASS_PARAMETERS)  # the four link masses, as the seed report identifies


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="identify domain parameters from real transitions (DROID or CMA-ES)")
    p.add_argument("--real", help="transitions (a .npz file or a Minari dataset folder or id) recorded on the real system (or the target domain); with --bench, the data replayed")
    p.add_argument("--backend", default="mujoco", choices=sorted(BACKENDS))
    add_backend_option(p)
    p.add_argument("--method", default="droid", choices=METHODS)
    p.add_argument("--mode", default="replay", choices=MODES,
                   help="replay: one step from each real state; rollout: run the policy in the simulator")
    p.add_argument("--parameters", default=DEFAULT_PARAMETERS,
                   help="comma-separated domain parameters to identify")
    p.add_argument("--start", default="source", help="start domain: preset or a parameters JSON file")
    p.add_argument("--iterations", type=int, help="DROID iterations M / CMA-ES generations (default 15)")
    p.add_argument("--step", type=float, help="DROID finite-difference probe step (default 0.05)")
    p.add_argument("--lr", type=float, help="DROID learning rate (default 0.5)")
    p.add_argument("--difference", choices=("central", "forward"), help="DROID finite difference (default central)")
    p.add_argument("--result", choices=DROID_RESULTS,
                   help="DROID's result: best (the lowest distance among the iterates and the mean of the last 5; "
                        "the default), last (the final iterate, the seed report's) or average (that mean)")
    p.add_argument("--sigma", type=float, help="CMA-ES initial step, relative to the start values (default 0.2)")
    p.add_argument("--popsize", type=int, help="CMA-ES population (default cma's, 8 for 4 parameters)")
    p.add_argument("--transitions", type=int, help="replay: real transitions used, a fixed random subset (default all)")
    p.add_argument("--rollout-episodes", type=int, help="rollout: simulated episodes per candidate (default as real)")
    p.add_argument("--policy", help="rollout: model file, random or smooth (default: the real file's meta)")
    p.add_argument("--stochastic", action="store_true", default=None,
                   help="rollout: sample the model policy's actions (default: as the real file was recorded)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="output JSON: identified parameters (train --train-domain reads it), history, cost")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--bench", action="store_true",
                   help="measure replay's physics steps/s, batched vs a plain Python loop; writes results/calibration_speed.json")
    p.add_argument("--bench-transitions", type=int, default=2000,
                   help="bench without --real: transitions collected (target domain, smooth policy, seed 0)")
    p.add_argument("--bench-repeats", type=int, default=3, help="bench: interleaved rounds (medians)")
    p.add_argument("--bench-threads", type=int, help="bench: mujoco.rollout threads (default one per CPU, at most 8)")
    p.add_argument("--bench-out", help="bench output JSON (default results/calibration_speed.json)")
    p.set_defaults(func=cmd_calibrate)


def _settings(args: argparse.Namespace) -> dict[str, object]:
    fields = {"iterations": args.iterations, "step": args.step, "lr": args.lr, "difference": args.difference,
              "result": args.result,
              "sigma": args.sigma, "popsize": args.popsize, "transitions": args.transitions,
              "rollout_episodes": args.rollout_episodes, "stochastic": args.stochastic}
    return {k: v for k, v in fields.items() if v is not None}


def cmd_calibrate(args: argparse.Namespace) -> None:
    if args.bench:
        _bench(args)
        return
    if args.real is None:
        raise CLIError("--real is required (a transitions file), unless --bench")
    if args.out is None:
        raise CLIError("--out is required (the parameters JSON to write)")
    out = output_file(args.out, "--out", ".json")
    settings = CalibrationSettings(**_settings(args))  # nonsense settings: ValueError, one line
    parameters = tuple(p.strip() for p in args.parameters.split(",") if p.strip())
    start = domain_arg(args.start)
    backend_options = backend_options_arg(args.backend, args.backend_option)
    if args.policy is not None and args.mode != "rollout":
        raise CLIError("--policy applies to --mode rollout only")
    if args.policy is not None and args.policy not in BUILTIN_POLICIES and not Path(args.policy).is_file():
        raise CLIError(f"--policy {args.policy!r} is neither a model file nor random or smooth")
    real = load_transitions(args.real)  # a file failing the checks: ValueError naming the problem
    result = calibrate(real, backend=args.backend, method=args.method, mode=args.mode, parameters=parameters,
                       start=start, policy=args.policy, settings=settings, seed=args.seed, progress=not args.quiet,
                       backend_options=backend_options)
    report = result.as_dict()
    report["command"] = _command(args)
    report["real"]["path"] = str(args.real)
    report[PROVENANCE_KEY] = provenance()
    atomic_write_json(out, report)
    values = ", ".join(f"{k} {v:.4f}" for k, v in result.parameters.items())
    print(f"{args.method} ({args.mode}) on {args.backend}: {values}; distance {result.history[0]:.4f} -> "
          f"{result.distance:.4f}; {result.sim_steps:,} physics steps in {result.seconds:.1f} s; wrote {out}")


def _bench(args: argparse.Namespace) -> None:
    args.transitions, args.repeats, args.threads, args.out = (args.bench_transitions, args.bench_repeats,
                                                              args.bench_threads, args.bench_out)
    cmd_calibration(args, old="dr-bench calibrate --bench")


def _command(args: argparse.Namespace) -> str:
    parts = ["dr-bench calibrate", f"--real {args.real}", f"--backend {args.backend}", f"--method {args.method}",
             f"--mode {args.mode}"]
    parts += [f"--backend-option {o}" for o in args.backend_option]
    if args.parameters != DEFAULT_PARAMETERS:
        parts.append(f"--parameters {args.parameters}")
    if args.start != "source":
        parts.append(f"--start {args.start}")
    for flag, value in (("--iterations", args.iterations), ("--step", args.step), ("--lr", args.lr),
                        ("--difference", args.difference), ("--sigma", args.sigma), ("--popsize", args.popsize),
                        ("--transitions", args.transitions), ("--rollout-episodes", args.rollout_episodes),
                        ("--policy", args.policy)):
        if value is not None:
            parts.append(f"{flag} {value}")
    if args.stochastic:
        parts.append("--stochastic")
    if args.seed:
        parts.append(f"--seed {args.seed}")
    parts.append(f"--out {args.out}")
    return " ".join(parts)
