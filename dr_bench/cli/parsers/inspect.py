"""``dr-bench inspect``'s options."""

from __future__ import annotations

import argparse

from dr_bench.cli.options import add_format_option

DESCRIPTION = """\
Read a Rerun recording written by dr-bench (--rerun on train, evaluate, ...) without a viewer.

  dr-bench inspect A.rrd                       summary: recordings, roots, episodes, steps, returns, parameters
  dr-bench inspect A.rrd --compare B.rrd       how B's trajectories differ from A's (episodes paired by root
                                               and number; by number when each file has one root)
  dr-bench inspect A.rrd --export out.npz      A's episodes as a transitions file (dr_bench.transitions.npz),
       [--root NAME]                           e.g. for diagnose; --root picks one root of several
  dr-bench inspect A.rrd --export DATASET      the same as a Minari dataset (a folder or an id namespace/name-vN)
       --format minari

A missing, truncated or foreign file is refused with one line on stderr (exit status 2).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="summarize, compare or export Rerun recordings (.rrd)",
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE.rrd", help="a recording written by dr-bench")
    action = p.add_mutually_exclusive_group()
    action.add_argument("--compare", metavar="B.rrd", help="compare FILE.rrd's trajectories with this one's")
    action.add_argument("--export", metavar="OUT.npz", help="write FILE.rrd's episodes as a transitions file "
                                                           "(or with --format minari a Minari dataset)")
    p.add_argument("--root", help="with --export: the entity root to export (needed when the file has several); "
                                  "with --compare: the root to take from both files")
    add_format_option(p, "--export")
    p.add_argument("--json", action="store_true", help="print the summary or comparison as JSON")
    p.set_defaults(run="dr_bench.cli.inspect:cmd_inspect", needs=((None, "dr-bench inspect", "rerun"),))
