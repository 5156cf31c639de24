"""The optional extras of ``pyproject.toml`` that a feature of the kit needs, found without importing them,
and the one line a feature says when its extra is not installed.

Pure data and ``importlib.util.find_spec``: the command line checks a command's extras before it imports
the command (nothing is written, no work is lost), and the modules that use an extra raise the same line.
"""

from __future__ import annotations

import importlib.util

#: extra -> the module its feature imports
EXTRA_MODULES = {"rerun": "rerun", "minari": "minari", "tensorboard": "tensorboard", "ray": "ray", "tune": "optuna"}


def has_extra(extra: str) -> bool:
    """Whether the module of ``extra`` can be imported here (found, not imported)."""
    try:
        return importlib.util.find_spec(EXTRA_MODULES[extra]) is not None
    except ValueError:  # a module already imported without a spec: it is there
        return True


def needs_extra(feature: str, extra: str) -> str:
    """What ``feature`` (e.g. ``"dr-bench train --rerun"``) says when ``extra`` is not installed."""
    return f"{feature} needs the {extra} extra: pip install 'dr-bench[{extra}]'"


__all__ = ["EXTRA_MODULES", "has_extra", "needs_extra"]
