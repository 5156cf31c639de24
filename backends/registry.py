"""The engines by name: each one's class and settings, and its robot or batch built."""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from pathlib import Path

from backends.base import HOPPER_ASSET, PhysicsBackend, RobotBatch
from backends.settings import check_values

#: engine name -> "module:Class"; imported on first use so that one engine need not load the other.
BACKENDS: dict[str, str] = {
    "mujoco": "backends.mujoco:MujocoBackend",
    "pybullet": "backends.pybullet:PyBulletBackend",
}


def backend_class(name: str) -> type[PhysicsBackend]:
    """The backend class registered under ``name``; ValueError listing the valid names otherwise."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; valid backends: {', '.join(sorted(BACKENDS))}")
    module_name, class_name = BACKENDS[name].split(":")
    return getattr(importlib.import_module(module_name), class_name)


def backend_settings(name: str) -> tuple[str, ...]:
    """The engine's own settings: the keywords its constructor takes besides the asset."""
    return tuple(n for n in inspect.signature(backend_class(name)).parameters if n != "asset")


def check_settings(name: str, options: Mapping[str, object]) -> None:
    """ValueError for a setting the engine called ``name`` does not take, or a value that does not fit its
    constructor's annotation (:mod:`backends.settings`)."""
    valid = backend_settings(name)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown setting(s) {', '.join(unknown)} for backend {name}; valid: {', '.join(valid)}")
    check_values(backend_class(name), options)


def make_backend(name: str, asset: str | Path = HOPPER_ASSET, **options: object) -> PhysicsBackend:
    """Build the robot in the engine called ``name``; ``options`` are the engine's own settings."""
    check_settings(name, options)
    return backend_class(name)(asset, **options)


def make_batch(name: str, n: int, asset: str | Path = HOPPER_ASSET, threads: int | None = None,
               **options: object) -> RobotBatch:
    """``n`` copies of the robot in the engine called ``name``, on up to ``threads`` cores (an engine
    setting named ``threads``, as MuJoCo's, counts as the same thing when ``threads`` is not given)."""
    check_settings(name, options)
    options = dict(options)
    if "threads" in options:
        engine_threads = options.pop("threads")
        threads = engine_threads if threads is None else threads
    return backend_class(name).make_batch(n, asset, threads=threads, **options)
