"""Helpers shared by the command modules: the user-error type and argument readers."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

RESULTS_DIR = Path("results")


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def parse_value(text: str) -> object:
    """A command-line value: an int, a float (``3e-4`` too, which YAML 1.1 reads as a string), else a
    YAML scalar (true/false, null, strings)."""
    import yaml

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


def add_backend_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backend-option", action="append", default=[], metavar="KEY=VALUE",
                        help="engine setting, e.g. solver_iterations=100 or emulate_armature=false (repeatable)")


def backend_options_arg(backend: str, pairs: Sequence[str]) -> dict[str, object]:
    """``--backend-option`` pairs, checked against the engine's own settings (its constructor keywords)."""
    from backends.base import backend_settings

    options = parse_settings(pairs, "--backend-option")
    valid = backend_settings(backend)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise CLIError(f"unknown --backend-option {', '.join(unknown)} for {backend}; valid: {', '.join(valid)}")
    return options


def domain_arg(text: str) -> str | dict[str, float]:
    """A preset name, or a JSON file of parameters (see :func:`dr_bench.domain.load_domain_file`)."""
    if text.endswith(".json"):
        from dr_bench.domain import load_domain_file

        try:
            return load_domain_file(text)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    return text


def report_ratios_and_write(result: dict, default_out: Path, out: str | None) -> None:
    """Print a speed benchmark's ratios against their targets and write its JSON (atomically)."""
    from dr_bench.io import atomic_write_json

    for label, ratio in result["ratios"].items():
        target = result["targets"].get(label)
        verdict = "" if target is None else f"  (target >= {target}: {'met' if ratio >= target else 'NOT met'})"
        print(f"ratio {label}: {ratio:.2f}{verdict}")
    path = Path(out or default_out)
    atomic_write_json(path, result)
    print(f"wrote {path}")
