"""``dr-bench collect``'s options."""

from __future__ import annotations

import argparse

from backends.registry import BACKENDS
from dr_bench.cli.options import add_backend_option, add_format_option, add_trust_model_argument, seed
from dr_bench.names import MAX_EPISODE_STEPS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="record transitions (the target domain stands in for the real robot)")
    p.add_argument("--backend", default="mujoco", choices=sorted(BACKENDS))
    p.add_argument("--domain", default="target", help="preset (source, target) or a parameters JSON file")
    add_backend_option(p)
    p.add_argument("--policy", default="random",
                   help="a saved model (dr-bench, SB3 PPO zip or rl-zoo3 folder), 'random' (uniform actions) or "
                        "'smooth' (AR(1) noise)")
    add_trust_model_argument(p)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=seed, default=0, help="episode k resets with seed + k")
    p.add_argument("--effect", action="append", default=[], metavar="NAME=VALUE",
                   help="an unmodelled effect added to the domain, e.g. joint_armature=2.0 (repeatable)")
    p.add_argument("--stochastic", action="store_true", help="sample a model policy's actions (default: its mean)")
    p.add_argument("--max-episode-steps", type=int, default=MAX_EPISODE_STEPS, help="time limit per episode")
    p.add_argument("--no-termination", action="store_true",
                   help="run every episode to --max-episode-steps, on after the hopper falls (long recordings; with "
                        "--gym-env use the env's keyword, e.g. --gym-kwargs '{\"terminate_when_unhealthy\": false}')")
    p.add_argument("--sensor-noise", type=float, default=0.0, metavar="LEVEL",
                   help="Gaussian noise of LEVEL times each state signal's spread on every recorded state, and the "
                        "observations made from the noisy states (what the diagnosis suite's noisy cases have; "
                        "drawn from --seed + 1); with --gym-env too")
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
