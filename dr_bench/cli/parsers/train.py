"""``dr-bench train``'s and ``dr-bench evaluate``'s options: train's settings are the fields of the run it makes
(:class:`dr_bench.run_fields.RunSpecFields`), evaluate's those of an evaluation
(:class:`dr_bench.rollout_settings.EvaluationSettings`)."""

from __future__ import annotations

import argparse

from dr_bench.cli.fields import add_fields
from dr_bench.cli.options import add_many_env_arguments, add_trust_model_argument, seed
from dr_bench.rollout_settings import EvaluationSettings
from dr_bench.run_fields import RunSpecFields

#: RunSpec fields that train sets by other options (--set, --n-envs, --preset) or not at all
TRAIN_BY_HAND = ("config", "backend_options", "randomizer")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train an agent in one domain, evaluating it in another")
    add_fields(p, RunSpecFields, skip=TRAIN_BY_HAND, types={"seed": seed})
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="hyperparameter override, e.g. baseline=whitened or learning_rate=3e-4 (repeatable)")
    add_many_env_arguments(p)
    p.add_argument("--out", required=True, help="run folder (re-running the same command resumes it)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--rerun", metavar="FILE.rrd",
                   help="record the final agent's evaluation episodes (root 'eval') to a Rerun file")
    add_trust_model_argument(p)
    p.set_defaults(run="dr_bench.cli.train:cmd_train", needs=(("rerun", "dr-bench train --rerun", "rerun"),))

    p = sub.add_parser("evaluate", help="evaluate a saved model deterministically")
    p.add_argument("model", help="a dr-bench model, a Stable-Baselines3 PPO zip or an rl-zoo3 model folder")
    add_fields(p, EvaluationSettings, types={"seed": seed})
    add_trust_model_argument(p)
    p.add_argument("--out", help="output JSON (default: beside the model)")
    p.add_argument("--rerun", metavar="FILE.rrd", help="record every episode (root 'eval') to a Rerun file")
    p.add_argument("--video", metavar="FILE.mp4", help="write a video of the first episode(s) (MuJoCo needs "
                                                     "an OpenGL backend: MUJOCO_GL=egl or osmesa, see README)")
    p.set_defaults(run="dr_bench.cli.train:cmd_evaluate", needs=(("rerun", "dr-bench evaluate --rerun", "rerun"),))
