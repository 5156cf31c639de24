"""``dr-bench agents``: list the algorithms and their hyperparameters."""

from __future__ import annotations

import argparse
import dataclasses

from dr_bench.agents import AGENTS


def cmd_agents(args: argparse.Namespace) -> None:
    for name in AGENTS:
        config_class = AGENTS[name].config_class
        print(f"{name}  ({config_class.__name__}; set with --set KEY=VALUE)")
        for field in dataclasses.fields(config_class):
            default = field.default if field.default is not dataclasses.MISSING else field.default_factory()  # type: ignore[misc]
            print(f"    {field.name} = {default!r}")
