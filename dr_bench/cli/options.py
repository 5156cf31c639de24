"""What every command's parser shares: the user-error type, value readers and the options several commands
take. Nothing here loads torch, an engine or SciPy (``dr-bench CMD --help`` builds every parser)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import yaml

from dr_bench.names import MANY_ENV_DEFAULT
from dr_bench.seeds import MAX_SEED, seed_error

RESULTS_DIR = Path("results")
TRANSITIONS_FORMATS = ("npz", "minari")


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def parse_value(text: str) -> object:
    """A command-line value: an int, a float (``3e-4`` too, which YAML 1.1 reads as a string), else a
    YAML scalar (true/false, null, strings)."""
    for number in (int, float):
        try:
            return number(text)
        except ValueError:
            pass
    return yaml.safe_load(text)


def parse_settings(pairs: Sequence[str], flag: str = "--set") -> dict[str, object]:
    """KEY=VALUE pairs; values are read as YAML scalars (numbers, true/false, strings)."""
    settings: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise CLIError(f"{flag} takes KEY=VALUE, got {pair!r}")
        settings[key] = parse_value(value)
    return settings


def seed(text: str) -> int:
    """An argparse type: a seed (:mod:`dr_bench.seeds`), so that a bad one is refused as the command line is
    read, before any work, with the option's name."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer from 0 to {MAX_SEED}, got {text!r}") from None
    error = seed_error(value)
    if error is not None:
        raise argparse.ArgumentTypeError(error)
    return value


def add_format_option(parser: argparse.ArgumentParser, flag: str) -> None:
    parser.add_argument("--format", choices=TRANSITIONS_FORMATS, default="npz",
                        help=f"npz: {flag} names a .npz transitions file; minari: {flag} names a Minari dataset, a "
                             "folder or an id namespace/name-vN (kept under MINARI_DATASETS_PATH, default "
                             "~/.minari/datasets; needs the minari extra)")


def add_trust_model_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trust-model", action="store_true",
                        help="also read a model's pickled parts (e.g. an rl-zoo3 vecnormalize.pkl): unpickling runs "
                             "code from the file, so only for files from a source you trust")


def add_backend_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backend-option", action="append", default=[], metavar="KEY=VALUE",
                        help="engine setting, e.g. solver_iterations=100 or emulate_armature=false (repeatable)")


def add_many_env_arguments(parser: argparse.ArgumentParser) -> None:
    """--n-envs, --preset and --threads, as train, benchmark, tune and quickstart take them."""
    parser.add_argument("--n-envs", type=int, metavar="N",
                        help=f"envs stepped per policy call (PPO only); N > 1 selects the {MANY_ENV_DEFAULT} "
                             "preset unless --preset names another (default: the preset's, 1 for zoo)")
    parser.add_argument("--preset", help="PPO hyperparameter preset: zoo (rl-zoo3's Hopper entry, the default), "
                                         "many-env (32 envs, constant learning rate), many-env-lin (its linear "
                                         "decay) or many-env-lin-64 (that with 64 envs x 32 steps, 8 epochs: faster); "
                                         "see dr_bench/agents/hyperparams/ppo.yml")
    parser.add_argument("--threads", type=int, metavar="T",
                        help="cores one many-env run may use (torch and the engine batch); "
                             "default: the machine's cores shared among the runs side by side")


def add_engine_arguments(parser: argparse.ArgumentParser, out: str = "--out") -> None:
    """The options of ``perf engines`` (and of the old ``backends --bench``)."""
    parser.add_argument("--steps", type=int, default=5000, help="env steps per candidate and round")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    parser.add_argument(out, dest="out", default=str(RESULTS_DIR / "backends.json"), help="output JSON")


def add_agent_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``perf agents`` (and of the old ``agents --bench``)."""
    parser.add_argument("--timesteps", type=int, default=4096, help="training steps per candidate and round")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--out", default=str(RESULTS_DIR / "agents_speed.json"), help="output JSON")


__all__ = ["CLIError", "RESULTS_DIR", "TRANSITIONS_FORMATS", "add_agent_arguments", "add_backend_option",
           "add_engine_arguments", "add_format_option", "add_many_env_arguments", "add_trust_model_argument",
           "parse_settings", "parse_value", "seed"]
