"""``dr-bench agents``' options."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agents", help="list the algorithms and their settings")
    p.set_defaults(run="dr_bench.cli.agents:cmd_agents")
