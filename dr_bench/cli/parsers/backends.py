"""``dr-bench backends``' options."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("backends", help="list the physics engines; measure their parity")
    p.add_argument("--parity", action="store_true", help="drive both engines with the same actions, write results/parity.json")
    p.add_argument("--parity-steps", type=int, default=100, help="env steps per action sequence (parity)")
    p.add_argument("--parity-out", help="parity output JSON (default results/parity.json)")
    p.set_defaults(run="dr_bench.cli.backends:cmd_backends")
