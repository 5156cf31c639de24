"""Options made from a settings dataclass's fields (:mod:`dr_bench.experiment_fields`): ``--eval-every`` is the
field ``eval_every``, with the field's default and help. Light: the parsers build them before a command runs."""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def flag(name: str, prefix: str = "") -> str:
    """The option of field ``name`` (``eval_every`` -> ``--eval-every``)."""
    return "--" + prefix + name.replace("_", "-")


def option_fields(cls: type, skip: Sequence[str]) -> list[tuple[dataclasses.Field, Any]]:
    """(field, its type) of each field of ``cls`` that is one option: the fields ``cls`` declares first (what the
    experiment is), then those it inherits (what it shares with others, such as each run's budget)."""
    hints = typing.get_type_hints(cls)
    own = set(vars(cls).get("__annotations__", {}))
    chosen = [f for f in dataclasses.fields(cls) if f.name not in skip]
    return [(f, hints[f.name]) for f in sorted(chosen, key=lambda f: f.name not in own)]


def _scalar(kind: Any) -> Any:
    """``int | None`` -> ``int``; other types as they are."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        return next(a for a in typing.get_args(kind) if a is not type(None))
    return kind


def add_fields(parser: argparse.ArgumentParser, cls: type, skip: Sequence[str] = (), prefix: str = "",
               types: Mapping[str, Callable[[str], Any]] | None = None) -> None:
    """One option per field of ``cls``: its flag, default and help from the field (tuples: comma-separated;
    the fields of a ``one_of`` group: mutually exclusive options; a field without a default: a required one).
    ``types``: a field's argparse type where the command line checks more than the field's type (a seed's
    range, refused as the line is read, as every command refuses it)."""
    groups: dict[str, Any] = {}
    for f, kind in option_fields(cls, skip):
        kwargs: dict[str, Any] = {"help": f.metadata["help"].replace("%", "%%")}
        if "choices" in f.metadata:
            kwargs["choices"] = f.metadata["choices"]
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            kwargs["required"] = True
            default = None
        else:
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        if kind is bool:
            kwargs["action"] = "store_true"
        elif typing.get_origin(kind) is tuple:
            kwargs["default"] = ",".join(map(str, default))
        else:
            kwargs["default"] = default
            if f.name in (types or {}):
                kwargs["type"] = types[f.name]  # type: ignore[index]
            elif _scalar(kind) is not str:
                kwargs["type"] = _scalar(kind)
        one_of = f.metadata.get("one_of")
        if one_of and one_of not in groups:
            groups[one_of] = parser.add_mutually_exclusive_group()
        (groups[one_of] if one_of else parser).add_argument(flag(f.name, prefix), **kwargs)


__all__ = ["add_fields", "flag", "option_fields"]
