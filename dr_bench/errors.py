"""The kit's refusals as types: a wrong setting names the setting as data (a command line turns ``field`` into
its option, ``eval_every`` -> ``--eval-every``, without reading the message); data a computation cannot use
is a :class:`DataError`, which a caller going through many inputs (the diagnosis suite) records and passes,
where any other error is a fault to see."""

from __future__ import annotations


class SettingError(ValueError):
    """A setting that is wrong: ``field`` names it; the message says what is wrong, starting with the field's name
    where it reads well that way (``eval_every must be a positive integer, got 0``)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


class DataError(ValueError):
    """Data that a computation cannot use as they are (too short to split into fitting and held-out parts,
    ...): a refusal of the input, not a fault of the code."""


__all__ = ["DataError", "SettingError"]
