"""The calibration's optimisers: DROID's finite-difference descent and CMA-ES, over an objective.

Each takes the objective (the distance of a batch of candidates, :mod:`.objectives`), the names of the
parameters it calibrates and the start domain, and returns the identified values, the distance history,
the parameters per iteration and the distance at the result.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cma
import numpy as np
from tqdm import tqdm

from dr_bench.calibration.objectives import Objective
from dr_bench.calibration_settings import CalibrationSettings
from dr_bench.domain.parameters import DomainParameters

CLIP = (0.01, 10.0)  # DROID's clip on every parameter


def droid(objective: Objective, names: Sequence[str], start: DomainParameters, settings: CalibrationSettings,
          progress: bool) -> tuple[np.ndarray, list[float], list[np.ndarray], float]:
    """The seed report's Algorithm 3 (see the package's docstring): (parameters, history, trace, final distance).
    The result is the iterate ``settings.result`` names (:func:`_droid_result`); the history and trace hold
    every iterate."""
    theta = np.array([getattr(start, n) for n in names], dtype=np.float64)
    h, p = settings.step, len(names)
    history: list[float] = []
    trace: list[np.ndarray] = []
    bar = tqdm(range(settings.iterations), disable=not progress, desc="droid", unit="it")
    for _ in bar:
        probes = [theta]
        for i in range(p):
            up = theta.copy()
            up[i] += h
            probes.append(up)
            if settings.difference == "central":
                down = theta.copy()
                down[i] -= h
                probes.append(down)
        d = objective([candidate(start, names, x) for x in probes])
        history.append(float(d[0]))
        trace.append(theta.copy())
        if settings.difference == "central":
            grad = (d[1::2] - d[2::2]) / (2 * h)
        else:
            grad = (d[1:] - d[0]) / h
        theta = np.clip(theta - settings.lr * grad, *CLIP)
        bar.set_postfix(distance=f"{d[0]:.4f}")
    final = float(objective([candidate(start, names, theta)])[0])
    history.append(final)
    trace.append(theta.copy())
    return _droid_result(objective, names, start, settings, history, trace)


def _droid_result(objective: Objective, names: Sequence[str], start: DomainParameters, settings: CalibrationSettings,
                  history: list[float], trace: list[np.ndarray]) -> tuple[np.ndarray, list[float], list[np.ndarray], float]:
    """DROID's result among its iterates (``settings.result``). The mean of the last iterates is a new point,
    evaluated once more and appended to the history and trace; "best" takes the lowest distance among every
    iterate and that mean (a descent still on its way down ends at its best iterate, one that oscillates
    around the minimum at the mean of the oscillation)."""
    if settings.result == "last":
        return trace[-1], history, trace, history[-1]
    theta = np.mean(trace[-settings.average_iterates:], axis=0)
    history = [*history, float(objective([candidate(start, names, theta)])[0])]
    trace = [*trace, theta.copy()]
    chosen = len(trace) - 1 if settings.result == "average" else int(np.argmin(history))  # the earliest of ties
    return trace[chosen].copy(), history, trace, history[chosen]


def cmaes(objective: Objective, names: Sequence[str], start: DomainParameters, settings: CalibrationSettings,
          seed: int, progress: bool) -> tuple[np.ndarray, list[float], list[np.ndarray], float]:
    """CMA-ES in coordinates relative to the start values: (parameters, history, trace, final distance)."""
    scale = np.array([getattr(start, n) for n in names], dtype=np.float64)
    options: dict[str, Any] = {
        "bounds": [list(CLIP[0] / scale), list(CLIP[1] / scale)],
        "seed": 1_000 + int(seed),  # cma treats 0 as "seed from the clock"
        "verbose": -9,
        "maxiter": settings.iterations,
        "tolfun": 1e-9,
        "tolx": 1e-6,
    }
    if settings.popsize is not None:
        options["popsize"] = settings.popsize
    global_state = np.random.get_state()  # cma seeds numpy's global generator; leave it as it was
    try:
        es = cma.CMAEvolutionStrategy(np.ones(len(names)), settings.sigma, options)
        history: list[float] = []
        trace: list[np.ndarray] = []
        best_d = float(objective([start])[0])
        history.append(best_d)
        trace.append(scale.copy())
        bar = tqdm(range(settings.iterations), disable=not progress, desc="cmaes", unit="gen")
        for _ in bar:
            if es.stop():
                break
            xs = es.ask()
            d = objective([candidate(start, names, scale * np.asarray(x)) for x in xs])
            es.tell(xs, d.tolist())
            i = int(np.argmin(d))
            best_d = min(best_d, float(d[i]))
            history.append(float(d[i]))
            trace.append(scale * np.asarray(xs[i]))
            bar.set_postfix(distance=f"{best_d:.4f}")
        # The result is the final mean of the search distribution (evaluated once more), not the best
        # candidate seen: with a noisy distance (rollout mode) the best sample is mostly the luckiest.
        theta = np.clip(scale * np.asarray(es.result.xfavorite, dtype=np.float64), *CLIP)
    finally:
        np.random.set_state(global_state)
    final = float(objective([candidate(start, names, theta)])[0])
    history.append(final)
    trace.append(theta.copy())
    return theta, history, trace, final


def candidate(start: DomainParameters, names: Sequence[str], values: np.ndarray) -> DomainParameters:
    """The start domain with the calibrated parameters set to ``values``."""
    return start.replace(**{n: float(v) for n, v in zip(names, values)})
