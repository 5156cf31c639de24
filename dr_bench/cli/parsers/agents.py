"""``dr-bench agents``' options."""

from __future__ import annotations

import argparse

from dr_bench.cli.options import add_agent_arguments


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agents", help="list the algorithms and their settings")
    p.add_argument("--bench", action="store_true", help="deprecated: dr-bench perf agents")
    add_agent_arguments(p)
    p.set_defaults(run="dr_bench.cli.agents:cmd_agents")
