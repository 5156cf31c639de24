"""The seeds the kit takes: integers from 0 to 2**32 - 1.

That is the range every consumer of a seed accepts: NumPy's legacy seeding (``np.random.seed``, which SB3's
``set_random_seed`` calls) refuses larger ones, Gymnasium refuses negative ones and torch's ``manual_seed``
overflows past 2**64. Episode ``k`` of a run resets with ``seed + k``, which Gymnasium takes at any size.
"""

from __future__ import annotations

import numpy as np

from dr_bench.errors import SettingError

MAX_SEED = 2**32 - 1


def seed_error(value: object) -> str | None:
    """Why ``value`` is not a seed, or None when it is one."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= MAX_SEED:
        return f"must be an integer from 0 to {MAX_SEED}, got {value!r}"
    return None


def check_seed(value: object, name: str = "seed") -> int:
    """``value`` as an int; a :class:`SettingError` of ``name`` when it is not a seed."""
    error = seed_error(value)
    if error is not None:
        raise SettingError(name, f"{name} {error}")
    return int(value)  # type: ignore[call-overload]


__all__ = ["MAX_SEED", "check_seed", "seed_error"]
