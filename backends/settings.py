"""The values an engine's settings take, read from its constructor's signature: ``solver_iterations: int``
takes a positive integer, ``emulate_armature: bool`` true or false, ``rotor_gear_ratio: float`` a finite number
and ``threads: int | None`` a positive integer or None. An engine's integer settings are counts (iterations,
threads), so they are at least 1; a range beyond that is the constructor's to check."""

from __future__ import annotations

import inspect
import math
import numbers
import types
import typing
from collections.abc import Mapping
from typing import Any


def _kinds(annotation: Any) -> tuple[tuple[Any, ...], bool]:
    """The types an annotation allows besides None, and whether it allows None."""
    union = isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union
    args = typing.get_args(annotation) if union else (annotation,)
    return tuple(a for a in args if a is not type(None)), type(None) in args


def value_error(annotation: Any, value: object) -> str | None:
    """Why ``value`` does not fit a setting annotated ``annotation`` (None when it fits, or when the annotation
    is none of bool, int, float and str: the constructor checks those)."""
    kinds, optional = _kinds(annotation)
    if value is None:
        return None if optional else "must be given a value, got None"
    checks = {
        bool: ("true or false", isinstance(value, bool)),
        int: ("a positive integer", isinstance(value, numbers.Integral) and not isinstance(value, bool)
              and value >= 1),  # type: ignore[operator]
        float: ("a finite number", isinstance(value, numbers.Real) and not isinstance(value, bool)
                and math.isfinite(value)),  # type: ignore[arg-type]
        str: ("a string", isinstance(value, str)),
    }
    known = [checks[k] for k in kinds if k in checks]
    if not known or any(ok for _, ok in known):
        return None
    wanted = " or ".join([text for text, _ in known] + (["null"] if optional else []))
    return f"must be {wanted}, got {value!r}"


def check_values(cls: type, options: Mapping[str, object]) -> None:
    """ValueError naming the first of ``options`` whose value does not fit its annotation in ``cls``'s
    constructor (options the constructor does not take are left to the caller)."""
    parameters = inspect.signature(cls).parameters
    hints = typing.get_type_hints(cls.__init__)  # type: ignore[misc]
    for key, value in options.items():
        if key in parameters:
            error = value_error(hints.get(key, parameters[key].annotation), value)
            if error is not None:
                raise ValueError(f"{key} {error}")


__all__ = ["check_values", "value_error"]
