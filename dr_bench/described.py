"""Dataclass fields that describe themselves, so that the command line builds an option from each
(:func:`dr_bench.cli.fields.add_fields`): its help, its choices, the group it is one of."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import MISSING, field, fields
from typing import Any


def param(default: Any = MISSING, *, help: str, default_factory: Any = MISSING, choices: Sequence[str] = (),
          one_of: str = "") -> Any:
    """A dataclass field that says what it is (``help``), where it is one of a few names which (``choices``),
    and the group of fields of which exactly one is given (``one_of``: the budget, timesteps or episodes)."""
    metadata: dict[str, Any] = {"help": help}
    if choices:
        metadata["choices"] = tuple(choices)
    if one_of:
        metadata["one_of"] = one_of
    return field(default=default, default_factory=default_factory, metadata=metadata)


def same_as(cls: type, name: str) -> Any:
    """A new field with the default and description of ``cls``'s field ``name``: a field that two settings
    classes share is written once."""
    (source,) = [f for f in fields(cls) if f.name == name]
    return field(default=source.default, default_factory=source.default_factory, metadata=source.metadata)


__all__ = ["param", "same_as"]
