"""``dr-bench diagnose``', ``diagnose-suite``', ``diagnose-cases``' options."""

from __future__ import annotations

import argparse

from backends.registry import BACKENDS
from dr_bench.cli.options import RESULTS_DIR, add_backend_option, add_trust_model_argument, seed

DIAGNOSIS_RESULTS = RESULTS_DIR / "diagnosis"


def register(sub: argparse._SubParsersAction) -> None:
    _diagnose(sub)
    _diagnose_suite(sub)
    _diagnose_cases(sub)


def _diagnose(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose", help="diagnose the gap between real transitions and a simulator")
    p.add_argument("real", help="transitions from the real system: a .npz file, or a Minari dataset (folder or id)")
    p.add_argument("--backend", default="mujoco", choices=sorted(BACKENDS), help="the simulator's engine")
    p.add_argument("--domain", default="target", help="the simulator's domain: preset or a parameters JSON file")
    add_backend_option(p)
    p.add_argument("--effects", help="candidate effects to consider, comma-separated (default: the whole library)")
    p.add_argument("--exclude", help="effects to leave out of the library, comma-separated")
    p.add_argument("--policy", metavar="MODEL",
                   help="a saved model (dr-bench, SB3 PPO zip or rl-zoo3 folder): also measure the return gap")
    add_trust_model_argument(p)
    p.add_argument("--seed", type=seed, default=0, help="split and subsampling seed")
    p.add_argument("--set", action="append", default=[], metavar="SETTING=VALUE",
                   help="change a setting of DiagnosisConfig (dr_bench/diagnosis/config.py), e.g. z=2.5 or "
                        "fit.interval_z=2.576 (repeatable; the report lists what was changed)")
    p.add_argument("--out", required=True, help="report JSON; plots go beside it (<stem>_where.png, <stem>_horizon.png)")
    p.add_argument("--rerun", metavar="FILE.rrd",
                   help="record held-out episodes: real, sim_before and sim_after (Rerun .rrd)")
    p.add_argument("--write-domain", metavar="FIX.json",
                   help="also write the simulator fix: the simulator's domain with the named effects at their fitted "
                        "values and intervals (a stand-in where the verdict is unexplained), for train --train-domain")
    p.add_argument("--quiet", action="store_true", help="no progress bar (the replayed steps, on a terminal)")
    p.set_defaults(run="dr_bench.cli.diagnose:cmd_diagnose", needs=(("rerun", "dr-bench diagnose --rerun", "rerun"),))


def _diagnose_suite(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose-suite", help="blind validation of the diagnosis on generated cases")
    p.add_argument("--cases", type=int, required=True, help="number of cases")
    p.add_argument("--seed", type=seed, default=1,
                   help="suite seed: 1 is the development seed settings are chosen on; each release of the "
                        "diagnosis takes a fresh test seed (2, then 3), run once after its settings are frozen "
                        "(default 1)")
    p.add_argument("--drawing", choices=("strength", "size"), default="strength",
                   help="effects sized by signal strength (a target lambda, the default) or by drawn sizes (the "
                        "drawing of the suites before)")
    p.add_argument("--baseline", action="store_true",
                   help="also score the joint-fit baseline (every library effect fitted at once, named when its "
                        "interval excludes the simulator's value) on every case")
    p.add_argument("--beside", metavar="SUITE_DIR",
                   help="another suite's folder (the development seed's): its rates beside these, per lambda bin, "
                        "in suite_beside.md")
    p.add_argument("--out", required=True, help="folder for the cases and tables (re-running resumes)")
    p.add_argument("--results-dir", default=str(DIAGNOSIS_RESULTS),
                   help="also write the tables here (default results/diagnosis; '' for none)")
    p.add_argument("--kinds", help="only the cases of these kinds, comma-separated (single, withheld, clean, pair, "
                                  "multi, multi_withheld), numbered as in the whole suite")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run="dr_bench.cli.diagnose:cmd_suite")


def _diagnose_cases(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose-cases", help="the two real-world-shaped cases: seed-report gap and engine gap")
    p.add_argument("--transitions", type=int, default=5000, help="transitions per real dataset (about)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--out", default=str(DIAGNOSIS_RESULTS), help="folder for the reports and plots")
    p.set_defaults(run="dr_bench.cli.diagnose:cmd_cases")
