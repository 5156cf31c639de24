"""Helpers shared by the commands' implementations: checks of their arguments and output paths (what their
parsers share is in :mod:`dr_bench.cli.options`)."""

from __future__ import annotations

import argparse
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from backends.registry import backend_settings, check_settings
from dr_bench.agents import with_env_count
from dr_bench.cli.fields import flag, option_fields
from dr_bench.cli.options import CLIError, parse_settings
from dr_bench.domain.parameters import PRESETS as DOMAIN_PRESETS
from dr_bench.domain.parameters import load_domain_file
from dr_bench.errors import SettingError
from dr_bench.io import atomic_write_json, check_output_file
from dr_bench.transitions.datasets import minari_target

BUDGET_ERROR = "give exactly one budget: --timesteps N or --episodes N"


def flagged(exc: Exception, flags: Mapping[str, str]) -> str:
    """A library error as one line naming its option: for a :class:`SettingError` of a field in ``flags`` (field ->
    option), the option in place of the field's name where the message starts with it, else before the message;
    the budget's options for the budget. Any other error as its message."""
    message = str(exc)
    field = exc.field if isinstance(exc, SettingError) else None
    if field == "budget":
        return BUDGET_ERROR
    if field not in flags:
        return message
    name, _, rest = message.partition(" ")
    return f"{flags[field]} {rest}" if name == field else f"{flags[field]}: {message}"


def items(text: str, flag: str) -> list[str]:
    """A comma-separated option's items; at least one."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise CLIError(f"{flag} needs at least one value")
    return items


def seeds_arg(text: str, flag: str = "--seeds") -> tuple[int, ...]:
    """A comma-separated option's integers."""
    try:
        return tuple(int(s) for s in items(text, flag))
    except ValueError:
        raise CLIError(f"{flag} takes comma-separated integers, got {text!r}") from None


def fields_from_args(cls: type, args: argparse.Namespace, skip: Sequence[str] = (), prefix: str = "") -> dict[str, Any]:
    """The values of :func:`add_fields`' options, as ``cls`` takes them."""
    values = {}
    for f, kind in option_fields(cls, skip):
        option = flag(f.name, prefix)
        value = getattr(args, option[2:].replace("-", "_"))
        if typing.get_origin(kind) is tuple:
            if typing.get_args(kind)[0] is int:
                value = seeds_arg(value, option)
            else:  # an empty list where the field's default is one
                value = tuple(items(value, option)) if value.strip() or f.default else ()
        values[f.name] = value
    return values


def build(cls: type, values: Mapping[str, Any], skip: Sequence[str] = (), prefix: str = "") -> Any:
    """``cls(**values)``; an error about a field names its option (``eval_every ...`` -> ``--eval-every ...``)."""
    try:
        return cls(**values)
    except ValueError as exc:
        raise CLIError(flagged(exc, {f.name: flag(f.name, prefix) for f, _ in option_fields(cls, skip)})) \
            from None


def output_file(path: str | Path, flag: str, suffix: str | None = None) -> Path:
    """An output file named by ``flag``, checked before any work: its suffix, not a folder, in a folder that
    is (or can be made) writable."""
    path = Path(path)
    if suffix is not None and path.suffix != suffix:
        raise CLIError(f"{flag} must name a {suffix} file, got {path}")
    return check_output_file(path, flag)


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


def backend_options_arg(backend: str, pairs: Sequence[str]) -> dict[str, object]:
    """``--backend-option`` pairs, checked against the engine's own settings (its constructor keywords)."""
    options = parse_settings(pairs, "--backend-option")
    valid = backend_settings(backend)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise CLIError(f"unknown --backend-option {', '.join(unknown)} for {backend}; valid: {', '.join(valid)}")
    try:
        check_settings(backend, options)  # each value against the type the engine's constructor declares
    except ValueError as exc:
        raise CLIError(f"--backend-option {exc}") from None
    return options


def domain_arg(text: str) -> str | dict[str, float]:
    """A preset name, or a JSON file of parameters (see :func:`dr_bench.domain.load_domain_file`): a name
    ending in .json, or any file there is (a preset's name stays the preset)."""
    if text not in DOMAIN_PRESETS and (text.endswith(".json") or Path(text).is_file()):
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


def many_env_config(algo: str, config: dict[str, object], n_envs: int | None, preset: str | None) -> dict[str, object]:
    """The algorithm's hyperparameter overrides with --n-envs and --preset applied
    (:func:`dr_bench.agents.with_env_count`)."""
    try:
        return with_env_count(algo, config, n_envs, preset)
    except SettingError as exc:
        raise CLIError(flagged(exc, {"n_envs": "--n-envs", "preset": "--preset"})) from None


def threads_arg(threads: int | None) -> int | None:
    if threads is not None and threads < 1:
        raise CLIError(f"--threads must be >= 1, got {threads}")
    return threads
