"""``dr-bench backends``: list the engines, measure their parity (their speed: ``dr-bench perf engines``)."""

from __future__ import annotations

import argparse

from backends.registry import BACKENDS, backend_class
from dr_bench.cli.options import RESULTS_DIR, CLIError
from dr_bench.experiments.parity import compare_engines
from dr_bench.io import atomic_write_json, check_output_file


def cmd_backends(args: argparse.Namespace) -> None:
    if not args.parity:
        for name in sorted(BACKENDS):
            cls = backend_class(name)
            print(f"{name:10s} {cls.version():10s} {BACKENDS[name]}")
        return
    _backends_parity(args)


def _backends_parity(args: argparse.Namespace) -> None:
    if args.parity_steps < 10:
        raise CLIError("--parity-steps must be >= 10")
    out = check_output_file(args.parity_out or RESULTS_DIR / "parity.json", "--parity-out")  # before the runs
    report = compare_engines(steps=args.parity_steps).as_dict()
    report["command"] = args.command_line
    labels = list(report["engines"])
    print(f"parity against {labels[0]} ({report['steps']} steps from the same state, target domain)")
    header = f"{'sequence':16s} {'engine':22s} " + " ".join(f"{'dq@' + c:>8s}" for c in ("1", "5", "10", "20", "50"))
    print(header + f" {'unhealthy at':>14s}")
    for seq, entry in report["sequences"].items():
        print(f"{seq:16s} {labels[0]:22s} {'':44s} {str(entry['first_unhealthy'][labels[0]]):>14s}")
        for label, diff in entry["difference"].items():
            cells = " ".join(f"{diff['qpos_at'].get(c, float('nan')):8.4f}" for c in ("1", "5", "10", "20", "50"))
            print(f"{'':16s} {label:22s} {cells} {str(entry['first_unhealthy'][label]):>14s}")
    atomic_write_json(out, report)
    print(f"wrote {out}")
