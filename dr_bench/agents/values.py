"""Type checks of hyperparameter values, before anything is built or written.

The values come from the command line (``--set hidden_size=2.5``), YAML or JSON: an integer field
refuses 2.5, a number refuses ``true``, NaN and infinity are refused, each with a message naming the
value. The types are the fields' own type hints (a config dataclass's, or SB3's constructor's).
"""

from __future__ import annotations

import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np


_NAMES = {dict: "a mapping", Mapping: "a mapping", str: "a string", bool: "true or false"}


def _accepted_types(hint: Any) -> set[Any]:
    """The plain types a type hint admits: ``int | None`` -> {int, NoneType}, ``dict[str, Any]`` -> {dict}."""
    union = isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union
    return {typing.get_origin(arg) or arg for arg in (typing.get_args(hint) if union else (hint,))}


def check_value_type(name: str, value: Any, hint: Any) -> None:
    """Refuse a value its type hint does not admit, with a message naming it: an integer field refuses
    2.5, a number refuses ``true``, NaN and infinity are refused. A string is admitted where a callable
    is (rl-zoo3 writes schedules as ``lin_0.3``)."""
    kinds = _accepted_types(hint)
    if value is None:
        ok = type(None) in kinds
    elif isinstance(value, (bool, np.bool_)):
        ok = bool in kinds
    elif isinstance(value, (int, np.integer)):
        ok = bool(kinds & {int, float})
    elif isinstance(value, (float, np.floating)):
        if (float in kinds or int in kinds) and not np.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value}")
        if float not in kinds and int in kinds:
            raise ValueError(f"{name} has the wrong type: it must be an integer, got {value}")
        ok = float in kinds
    elif isinstance(value, str):
        ok = bool(kinds & {str, Callable})
    elif isinstance(value, Mapping):
        ok = bool(kinds & {dict, Mapping})
    else:
        ok = not kinds & {int, float, bool, str, dict}
    if not ok and Any not in kinds:
        expected = "an integer" if kinds & {int, float} == {int} else "a number" if kinds & {int, float} else \
            " or ".join(sorted(_NAMES.get(k, getattr(k, "__name__", str(k))) for k in kinds if k is not type(None)))
        raise ValueError(f"{name} has the wrong type: it must be {expected}, got {value!r}")
