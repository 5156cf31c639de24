"""``dr-bench collect``'s options."""

from __future__ import annotations

import argparse

from dr_bench.cli.fields import add_fields
from dr_bench.cli.options import add_backend_option, add_format_option, add_trust_model_argument, seed
from dr_bench.rollout_settings import CollectionSettings


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="record transitions (the target domain stands in for the real robot)")
    add_fields(p, CollectionSettings, types={"seed": seed})
    add_backend_option(p)
    add_trust_model_argument(p)
    p.add_argument("--effect", action="append", default=[], metavar="NAME=VALUE",
                   help="an unmodelled effect added to the domain, e.g. joint_armature=2.0 (repeatable)")
    p.add_argument("--out", required=True, help="output transitions file (.npz), or with --format minari a Minari "
                                                "dataset (folder or id)")
    add_format_option(p, "--out")
    p.add_argument("--rerun", metavar="FILE.rrd", help="also record the episodes to a Rerun recording (root 'collect')")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--gym-env", metavar="ID", help="collect from this registered Gymnasium env instead (Hopper's "
                   "11 observations and 3 actions, e.g. Hopper-v5; the full state when it is a MuJoCo env), with "
                   "--policy random or smooth")
    p.add_argument("--gym-kwargs", metavar="JSON", default="{}", help="keyword arguments for gymnasium.make")
    p.set_defaults(run="dr_bench.cli.collect:cmd_collect", needs=(("rerun", "dr-bench collect --rerun", "rerun"),))
