"""``dr-bench report``'s options."""

from __future__ import annotations

import argparse

from dr_bench.names import PRIMARY_SCORE, SCORE_DESCRIPTIONS, SCORES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="summarize finished runs over seeds: table (md, json), tidy curves (csv), plot (png); "
                                      "or write a benchmark folder's tables again (--benchmark)")
    p.add_argument("runs", nargs="*", help="run folders (written by dr-bench train); unfinished ones are skipped")
    p.add_argument("--benchmark", metavar="DIR",
                   help="instead: write the tables and figures of this benchmark folder again from its runs (both "
                        "scores, the primary first), training nothing")
    p.add_argument("--by", default="algo,backend,train_domain,eval_domain",
                   help="spec fields that define a group, comma-separated (dotted names reach into config)")
    p.add_argument("--panel", default="backend", help="spec field with one plot panel per value")
    p.add_argument("--score", default=PRIMARY_SCORE, choices=SCORES,
                   help="a run's score: " + "; ".join(f"{k}: {v}" for k, v in SCORE_DESCRIPTIONS.items()).replace("%", "%%"))
    p.add_argument("--x", default="timesteps", choices=("timesteps", "episodes", "wall_seconds"), help="plot x axis")
    p.add_argument("--title", default="", help="plot title")
    p.add_argument("--against", metavar="FIELD=VALUE",
                   help="also give each group's probability of improvement over the group equal in the other --by "
                        "fields whose FIELD is VALUE (e.g. config.baseline=none)")
    p.add_argument("--out", help="output prefix: writes PREFIX.md, PREFIX.json, PREFIX_curves.csv, PREFIX.png")
    p.set_defaults(run="dr_bench.cli.report:cmd_report")
