"""The error of a wrong setting, which names the setting as data: a command line turns ``field`` into its
option (``eval_every`` -> ``--eval-every``) without reading the message."""

from __future__ import annotations


class SettingError(ValueError):
    """A setting that is wrong: ``field`` names it; the message says what is wrong, starting with the field's name
    where it reads well that way (``eval_every must be a positive integer, got 0``)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


__all__ = ["SettingError"]
