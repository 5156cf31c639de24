"""``dr-bench calibrate``'s options."""

from __future__ import annotations

import argparse

from backends.registry import BACKENDS
from dr_bench.calibration_settings import CalibrationSettings
from dr_bench.cli.fields import add_fields
from dr_bench.cli.options import add_backend_option, seed
from dr_bench.domain.parameters import MASS_PARAMETERS
from dr_bench.names import CALIBRATION_METHODS, CALIBRATION_MODES

DEFAULT_PARAMETERS = ",".join(MASS_PARAMETERS)  # the four link masses, as the seed report identifies
#: the calibration settings that are no option of the command (the env's time limit, the engine's threads and
#: batching; --stochastic is one of three states, below)
SETTINGS_NOT_OPTIONS = ("average_iterates", "max_episode_steps", "stochastic", "threads", "batched")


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
    add_fields(p, CalibrationSettings, skip=SETTINGS_NOT_OPTIONS)
    p.add_argument("--policy", help="rollout: model file, random or smooth (default: the real file's meta)")
    p.add_argument("--stochastic", action="store_true", default=None,
                   help="rollout: sample the model policy's actions (default: as the real file was recorded)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--out", help="output JSON: identified parameters (train --train-domain reads it), history, cost")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run="dr_bench.cli.calibrate:cmd_calibrate")
