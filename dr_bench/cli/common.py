"""Helpers shared by the command modules: the user-error type and argument readers."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path

import yaml

from backends.base import backend_settings
from dr_bench.agents import AGENTS, agent_class
from dr_bench.agents.ppo import MANY_ENV_DEFAULT, PRESETS
from dr_bench.domain.parameters import load_domain_file
from dr_bench.io import atomic_write_json, check_output_file
from dr_bench.rollout.datasets import minari_target, write_minari
from dr_bench.rollout.transitions import Transitions, write_transitions

RESULTS_DIR = Path("results")
BUDGET_ERROR = "give exactly one budget: --timesteps N or --episodes N"


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def flagged(message: str, flags: Mapping[str, str]) -> str:
    """A library error with the option in place of the parameter it starts with (and the budget's options)."""
    if message.startswith("give exactly one budget"):
        return BUDGET_ERROR
    name, _, rest = message.partition(" ")
    return f"{flags[name]} {rest}" if name in flags else message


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


def output_file(path: str | Path, flag: str, suffix: str | None = None) -> Path:
    """An output file named by ``flag``, checked before any work: its suffix, not a folder, in a folder that
    is (or can be made) writable."""
    path = Path(path)
    if suffix is not None and path.suffix != suffix:
        raise CLIError(f"{flag} must name a {suffix} file, got {path}")
    return check_output_file(path, flag)


TRANSITIONS_FORMATS = ("npz", "minari")


def add_format_option(parser: argparse.ArgumentParser, flag: str) -> None:
    parser.add_argument("--format", choices=TRANSITIONS_FORMATS, default="npz",
                        help=f"npz: {flag} names a .npz transitions file; minari: {flag} names a Minari dataset, a "
                             "folder or an id namespace/name-vN (kept under MINARI_DATASETS_PATH, default "
                             "~/.minari/datasets; needs the minari extra)")


def transitions_output(text: str, data_format: str, flag: str) -> str | Path:
    """Where transitions of ``data_format`` go, checked before any work (nothing written)."""
    if data_format == "npz":
        return output_file(text, flag, ".npz")
    if Path(text).suffix == ".npz":
        raise CLIError(f"{flag} {text} names a .npz file, but --format minari writes a Minari dataset (a folder or "
                       "an id namespace/name-vN)")
    try:
        minari_target(text)
    except ValueError as exc:
        raise CLIError(f"{flag}: {exc}") from None
    return text


def write_transitions_as(target: str | Path, data: Transitions, data_format: str) -> tuple[Transitions, str]:
    """Write ``data`` where :func:`transitions_output` said; what was written and a name for it."""
    if data_format == "npz":
        return write_transitions(target, data), str(target)
    folder, dataset_id = write_minari(target, data)
    return data, f"Minari dataset {dataset_id} ({folder})"


def add_trust_model_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trust-model", action="store_true",
                        help="also read a model's pickled parts (e.g. an rl-zoo3 vecnormalize.pkl): unpickling runs "
                             "code from the file, so only for files from a source you trust")


def add_backend_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backend-option", action="append", default=[], metavar="KEY=VALUE",
                        help="engine setting, e.g. solver_iterations=100 or emulate_armature=false (repeatable)")


def backend_options_arg(backend: str, pairs: Sequence[str]) -> dict[str, object]:
    """``--backend-option`` pairs, checked against the engine's own settings (its constructor keywords)."""
    options = parse_settings(pairs, "--backend-option")
    valid = backend_settings(backend)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise CLIError(f"unknown --backend-option {', '.join(unknown)} for {backend}; valid: {', '.join(valid)}")
    return options


def domain_arg(text: str) -> str | dict[str, float]:
    """A preset name, or a JSON file of parameters (see :func:`dr_bench.domain.load_domain_file`)."""
    if text.endswith(".json"):
        try:
            return load_domain_file(text)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    return text


def report_ratios_and_write(result: dict, default_out: Path, out: str | None) -> None:
    """Print a speed benchmark's ratios against their targets and write its JSON (atomically)."""
    for label, ratio in result["ratios"].items():
        target = result["targets"].get(label)
        verdict = "" if target is None else f"  (target >= {target}: {'met' if ratio >= target else 'NOT met'})"
        print(f"ratio {label}: {ratio:.2f}{verdict}")
    path = Path(out or default_out)
    atomic_write_json(path, result)
    print(f"wrote {path}")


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


def many_env_config(algo: str, config: dict[str, object], n_envs: int | None, preset: str | None) -> dict[str, object]:
    """The algorithm's hyperparameter overrides with --n-envs and --preset applied (checked)."""
    klass = agent_class(algo)
    if n_envs is not None and (n_envs < 1):
        raise CLIError(f"--n-envs must be >= 1, got {n_envs}")
    if preset is not None and not klass.vector_env:
        raise CLIError(f"--preset is for ppo; {algo} has no presets")
    if preset is not None and preset not in PRESETS:
        raise CLIError(f"unknown --preset {preset!r}; valid: {', '.join(PRESETS)}")
    if n_envs is not None and n_envs > 1 and not klass.vector_env:
        valid = ", ".join(name for name, klass in AGENTS.items() if klass.vector_env)
        raise CLIError(f"--n-envs {n_envs} needs an algorithm that trains in many envs at once: {valid} "
                       f"({algo} trains in one)")
    config = dict(config)
    if klass.vector_env:
        if preset is not None:
            config["preset"] = preset
        elif n_envs is not None and n_envs > 1:
            config.setdefault("preset", MANY_ENV_DEFAULT)
        if n_envs is not None:
            config["n_envs"] = n_envs
    return config


def threads_arg(threads: int | None) -> int | None:
    if threads is not None and threads < 1:
        raise CLIError(f"--threads must be >= 1, got {threads}")
    return threads
