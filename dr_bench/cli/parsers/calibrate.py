"""``dr-bench calibrate``'s options."""

from __future__ import annotations

import argparse

from backends.registry import BACKENDS
from dr_bench.calibration_settings import CalibrationSettings
from dr_bench.cli.options import add_backend_option, seed
from dr_bench.domain.parameters import MASS_PARAMETERS
from dr_bench.names import CALIBRATION_METHODS, CALIBRATION_MODES, DROID_RESULTS

DEFAULT_PARAMETERS = ",".join(MASS_PARAMETERS)  # the four link masses, as the seed report identifies
DEFAULTS = CalibrationSettings()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="identify domain parameters from real transitions (DROID or CMA-ES)")
    p.add_argument("--real", help="transitions (a .npz file or a Minari dataset folder or id) recorded on the real system (or the target domain)")
    p.add_argument("--backend", default="mujoco", choices=sorted(BACKENDS))
    add_backend_option(p)
    p.add_argument("--method", default="droid", choices=CALIBRATION_METHODS)
    p.add_argument("--mode", default="replay", choices=CALIBRATION_MODES,
                   help="replay: one step from each real state; rollout: run the policy in the simulator")
    p.add_argument("--parameters", default=DEFAULT_PARAMETERS,
                   help="comma-separated domain parameters to identify")
    p.add_argument("--start", default="source", help="start domain: preset or a parameters JSON file")
    p.add_argument("--iterations", type=int,
                   help=f"DROID iterations M / CMA-ES generations (default {DEFAULTS.iterations})")
    p.add_argument("--step", type=float, help=f"DROID finite-difference probe step (default {DEFAULTS.step})")
    p.add_argument("--lr", type=float, help=f"DROID learning rate (default {DEFAULTS.lr})")
    p.add_argument("--difference", choices=("central", "forward"),
                   help=f"DROID finite difference (default {DEFAULTS.difference})")
    p.add_argument("--result", choices=DROID_RESULTS,
                   help=f"DROID's result (default {DEFAULTS.result}): best (the lowest distance among the iterates "
                        f"and the mean of the last {DEFAULTS.average_iterates}), last (the final iterate, the seed "
                        "report's) or average (that mean)")
    p.add_argument("--sigma", type=float,
                   help=f"CMA-ES initial step, relative to the start values (default {DEFAULTS.sigma})")
    p.add_argument("--popsize", type=int, help="CMA-ES population (default cma's, 8 for 4 parameters)")
    p.add_argument("--transitions", type=int, help="replay: real transitions used, a fixed random subset (default all)")
    p.add_argument("--rollout-episodes", type=int, help="rollout: simulated episodes per candidate (default as real)")
    p.add_argument("--policy", help="rollout: model file, random or smooth (default: the real file's meta)")
    p.add_argument("--stochastic", action="store_true", default=None,
                   help="rollout: sample the model policy's actions (default: as the real file was recorded)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--out", help="output JSON: identified parameters (train --train-domain reads it), history, cost")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run="dr_bench.cli.calibrate:cmd_calibrate")
