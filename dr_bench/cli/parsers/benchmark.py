"""``dr-bench benchmark``'s, ``dr-bench quickstart``'s and ``dr-bench tune``'s options: most of them made from
the fields of the settings they build (:mod:`dr_bench.experiment_fields`, :func:`dr_bench.cli.fields.add_fields`)."""

from __future__ import annotations

import argparse

from dr_bench.cli.fields import add_fields
from dr_bench.cli.options import add_many_env_arguments
from dr_bench.experiment_fields import DroidSetupFields, GridFields, TuneSpecFields
from dr_bench.names import EXECUTORS

QUICKSTART_OUT = "results/quickstart"
#: options made by hand: fields read from several options (or none)
GRID_BY_HAND = ("algo_config", "calibration")
TUNE_BY_HAND = ("stages", "algo_config", "calibration")
CALIBRATION_BY_HAND = ("seed", "settings")
CALIBRATION_PREFIX = "calib-"


def _add_executor(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=2, help="runs at a time (local pool) or Ray CPUs (local Ray)")
    p.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="local: a process pool on this machine; ray: each run a Ray task")
    p.add_argument("--ray-address", help="an existing Ray cluster (default: start a local Ray for the run)")
    p.add_argument("--ray-insecure", action="store_true",
                   help="submit to a --ray-address cluster that runs without token authentication (anyone who can "
                        "reach it can run code there); refused without this option")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_calibration(p: argparse.ArgumentParser) -> None:
    add_fields(p, DroidSetupFields, skip=CALIBRATION_BY_HAND, prefix=CALIBRATION_PREFIX)
    p.add_argument("--calib-set", action="append", default=[], metavar="KEY=VALUE",
                   help="calibration setting (iterations, step, lr, transitions, ...; repeatable; default lr=0.5)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("benchmark", help="configurations x engines x algorithms x seeds, evaluated on the target domain")
    add_fields(p, GridFields, skip=GRID_BY_HAND)
    p.add_argument("--rerun", action="store_true",
                   help="one Rerun recording per run: its final evaluation episodes in runs/<run>/eval.rrd")
    p.add_argument("--tuned-in", action="append", default=[], metavar="TUNE_DIR",
                   help="a dr-bench tune folder whose best settings this grid runs (repeatable): checked against the "
                        "grid's, and the summary says whether the grid's seeds were held out from it")
    p.add_argument("--droid-params", action="append", default=[], metavar="BACKEND=FILE",
                   help="use these parameters (dr-bench calibrate's output) for droid on BACKEND instead of calibrating")
    _add_calibration(p)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="hyperparameter override for every algorithm of --algos (repeatable)")
    _add_executor(p)
    add_many_env_arguments(p)
    p.add_argument("--out", help="results folder (re-running the same command runs only missing or failed runs)")
    p.set_defaults(run="dr_bench.cli.benchmark:cmd_benchmark",
                   needs=(("rerun", "dr-bench benchmark --rerun", "rerun"),))

    p = sub.add_parser("quickstart", help="a few minutes on 2 cores: DROID's calibration and the gap diagnosis of the "
                                          "seed report's gap, with their uncertainty, and the committed benchmark's table")
    p.add_argument("--out", default=QUICKSTART_OUT, help="folder for the data, reports and quickstart.md")
    p.add_argument("--seeds", default="0,1,2", help="data seeds of the calibration (its spread over them)")
    p.add_argument("--backends", default="mujoco,pybullet", help="engines calibrated, comma-separated")
    p.add_argument("--no-diagnosis", action="store_true", help="leave out the gap diagnosis")
    p.add_argument("--quiet", action="store_true", help="print only where the results went")
    p.set_defaults(run="dr_bench.cli.benchmark:cmd_quickstart")

    p = sub.add_parser("tune", help="the seed report's hyperparameter grids (staged) or an Optuna search")
    add_fields(p, TuneSpecFields, skip=TUNE_BY_HAND)
    p.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="search this instead of the built-in grids (repeatable; one stage; phi and eta allowed)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="fixed hyperparameter for every setting searched (repeatable), e.g. the learning rate a "
                        "previous tuning chose")
    _add_calibration(p)
    _add_executor(p)
    add_many_env_arguments(p)
    p.add_argument("--out", required=True, help="results folder (re-running resumes)")
    p.set_defaults(run="dr_bench.cli.benchmark:cmd_tune")
