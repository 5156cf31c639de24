"""``dr-bench calibrate``: identify domain parameters from real transitions (DROID or CMA-ES)."""

from __future__ import annotations

import argparse
from pathlib import Path

from dr_bench.calibration import CalibrationSettings, calibrate
from dr_bench.cli.common import backend_options_arg, domain_arg, output_file
from dr_bench.cli.fields import option_fields
from dr_bench.cli.options import CLIError
from dr_bench.cli.parsers.calibrate import SETTINGS_NOT_OPTIONS
from dr_bench.io import atomic_write_json
from dr_bench.names import BUILTIN_POLICIES
from dr_bench.provenance import PROVENANCE_KEY, provenance
from dr_bench.transitions.datasets import load_transitions


def _settings(args: argparse.Namespace) -> dict[str, object]:
    """The calibration settings the options give (those not given are at their defaults)."""
    given = {f.name: getattr(args, f.name) for f, _ in option_fields(CalibrationSettings, SETTINGS_NOT_OPTIONS)}
    return given | ({"stochastic": args.stochastic} if args.stochastic is not None else {})


def cmd_calibrate(args: argparse.Namespace) -> None:
    if args.real is None:
        raise CLIError("--real is required (a transitions file)")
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
    report["command"] = args.command_line
    report["real"]["path"] = str(args.real)
    report[PROVENANCE_KEY] = provenance()
    atomic_write_json(out, report)
    values = ", ".join(f"{k} {v:.4f}" for k, v in result.parameters.items())
    print(f"{args.method} ({args.mode}) on {args.backend}: {values}; distance {result.history[0]:.4f} -> "
          f"{result.distance:.4f}; {result.sim_steps:,} physics steps in {result.seconds:.1f} s; wrote {out}")

