"""Shared fixtures: every test that touches physics runs on both engines through ``backend``.

``tests/unit`` holds fast tests of one part; ``tests/integration`` trains, runs commands and pools, and is
marked ``slow`` (``python -m pytest -m "not slow"`` runs the unit tests only; CI runs both)."""

from __future__ import annotations

from pathlib import Path

import ctypes.util

import gymnasium as gym
import pytest

import dr_bench  # noqa: F401  (registers dr_bench/Hopper-v0)
from backends.base import BACKENDS

ENGINES = sorted(BACKENDS)


@pytest.fixture(params=ENGINES)
def backend(request: pytest.FixtureRequest) -> str:
    """The name of a physics engine; tests using it run once per engine."""
    return request.param


@pytest.fixture
def make_env(backend: str):
    """Factory for the kit's Hopper on the fixture's engine; closes what it made."""
    made: list[gym.Env] = []

    def factory(**kwargs) -> gym.Env:
        env = gym.make("dr_bench/Hopper-v0", backend=backend, **kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


def no_gl_for(backend: str) -> bool:
    """Whether ``backend`` cannot draw here for want of a library: MuJoCo without libEGL or libOSMesa
    (PyBullet's TinyRenderer needs none). Rendering tests skip only then, and fail otherwise."""
    return backend == "mujoco" and not (ctypes.util.find_library("EGL") or ctypes.util.find_library("OSMesa"))


class RunKilled(BaseException):
    """Raised in place of a kill signal by :func:`train_killed_after`."""


def train_killed_after(monkeypatch: pytest.MonkeyPatch, spec, out, points: int) -> None:
    """Run ``train(spec, out)`` as if the process were killed right after its ``points``-th checkpoint."""
    from dr_bench import training

    original = training._Run.evaluate_point
    calls = {"n": 0}

    def dies_after_point(self, agent):
        original(self, agent)
        calls["n"] += 1
        if calls["n"] == points:
            raise RunKilled

    monkeypatch.setattr(training._Run, "evaluate_point", dies_after_point)
    try:
        with pytest.raises(RunKilled):
            training.train(spec, out, progress=False)
    finally:
        monkeypatch.setattr(training._Run, "evaluate_point", original)


def train_killed_between_writes(monkeypatch: pytest.MonkeyPatch, spec, out, points: int) -> None:
    """Run ``train(spec, out)`` as if killed after the ``points``-th checkpoint.zip was written but before the
    progress.json that commits it."""
    from dr_bench import training

    original = training.atomic_write_json
    calls = {"n": 0}

    def dies_before_progress(path, data):
        if Path(path).name == training.PROGRESS:
            calls["n"] += 1
            if calls["n"] == points:
                raise RunKilled
        return original(path, data)

    monkeypatch.setattr(training, "atomic_write_json", dies_before_progress)
    try:
        with pytest.raises(RunKilled):
            training.train(spec, out, progress=False)
    finally:
        monkeypatch.setattr(training, "atomic_write_json", original)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if "integration" in item.path.parts:
            item.add_marker(pytest.mark.slow)
