"""Cases drawn by signal strength: each effect of a case is sized so that its lambda (the noncentrality of
an oracle's paired test on the diagnosis' held-out rows, :mod:`dr_bench.diagnosis.power`) is near a drawn
target, instead of its size being drawn.

A case's targets: its weakest effect's lambda is log-uniform over :data:`LAMBDA_RANGE`, each other effect's
log-uniform between that and the range's top (:func:`draw_targets`). :func:`size_case` then resizes the
effects on the case's own data: lambda grows about as the square of a small change where the sensor noise
dominates its standard error, so each round scales every resizable effect's change from the target domain
(in the fit's coordinate: the log of a mass, gain or friction; the value of damping and armature) by
sqrt(target / lambda), clipped to :data:`MAX_FACTOR` and to the effect's bounds less a margin
(:func:`sizing_range`), and measures again.

What is not resized: an integer action delay (its smallest change is one step) and the observation noise
(not replayed, it is part of the data's noise) keep their drawn size; so does every effect of a case
without sensor noise, where lambda is set by the change's consistency across episodes, not its size
(power.py's docstring). Nor does an effect grow past where its lambda levels off for that reason: a step
up that raises lambda by less than the step (not its square) is taken back. With a suite's file sizes this
caps lambda at a few hundred, whatever the target. The lambdas are measured and recorded all the same:
the tables bin every case by its measured weakest lambda, never by the target.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from dr_bench.diagnosis.fit import LOG_EFFECTS
from dr_bench.diagnosis.power import case_lambdas
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import TARGET
from dr_bench.rollout.replay import make_simulator
from dr_bench.transitions.npz import Transitions

CaseSpec = Any  # a :class:`.cases.CaseSpec` (cases draws its targets here: no import back)
#: the span of the weakest effect's target lambda (log-uniform)
LAMBDA_RANGE = (1.0, 1e4)
#: sizing rounds, and the ratio to the target at which an effect counts as sized
ROUNDS, CLOSE_ENOUGH = 3, 1.3
#: a resized effect stays within this factor of the target domain's value (log effects) or this many
#: times its value as an offset (damping, armature): a case stays a plausible robot
MAX_FACTOR = 4.0
#: a resized effect also stays this share of the way short of its effect's bounds, from the target domain's
#: value (in the fit's coordinate): a fit's search ends at the bounds, so a truth on one measures the bound
#: (its interval and tests cut there), not the diagnosis
BOUND_MARGIN = 0.25
FIXED_SIZE = ("action_delay", "observation_noise")


def sizing_settings() -> dict[str, float]:
    """The settings a case is sized with, recorded in its file: a suite resumed under other ones makes the
    case again rather than keep sizes these settings would not give."""
    return {"rounds": ROUNDS, "close_enough": CLOSE_ENOUGH, "max_factor": MAX_FACTOR, "bound_margin": BOUND_MARGIN}


def draw_targets(names: list[str], rng: np.random.Generator) -> dict[str, float]:
    """Target lambdas for a case's effects: the weakest (a random one of them) log-uniform over
    :data:`LAMBDA_RANGE`, each other log-uniform between it and the range's top."""
    resizable = [n for n in names if n not in FIXED_SIZE]
    if not resizable:
        return {}
    low, high = (math.log(v) for v in LAMBDA_RANGE)
    weakest = float(rng.uniform(low, high))
    targets = {n: float(math.exp(rng.uniform(weakest, high))) for n in resizable}
    targets[str(rng.choice(resizable))] = float(math.exp(weakest))
    return targets


def _offset(name: str, value: float, nominal: float) -> float:
    return math.log(value / nominal) if name in LOG_EFFECTS else value - nominal


def sizing_range(name: str) -> tuple[float, float]:
    """The values a resized effect may take: its bounds, each brought :data:`BOUND_MARGIN` of the way in
    towards the target domain's value, in the fit's coordinate."""
    nominal = EFFECTS[name].value_in(TARGET)
    inside = 1.0 - BOUND_MARGIN
    if name in LOG_EFFECTS:
        low, high = (float(nominal * (end / nominal) ** inside) for end in EFFECTS[name].bounds)
    else:
        low, high = (float(nominal + inside * (end - nominal)) for end in EFFECTS[name].bounds)
    return low, high


def _from_offset(name: str, offset: float, nominal: float) -> float:
    if name in LOG_EFFECTS:
        offset = max(-math.log(MAX_FACTOR), min(math.log(MAX_FACTOR), offset))
        value = nominal * math.exp(offset)
    else:
        reach = MAX_FACTOR * max(nominal, 1.0)
        value = nominal + max(-reach, min(reach, offset))
    low, high = sizing_range(name)
    return float(min(max(value, low), high))


def _step(name: str, old: float, new: float) -> float:
    """The factor a resizing took the change from the target domain by (after its clipping)."""
    nominal = EFFECTS[name].value_in(TARGET)
    before = _offset(name, old, nominal)
    return _offset(name, new, nominal) / before if before else 1.0


def _values(spec: CaseSpec) -> dict[str, float]:
    return {n: float(v) for n, v in spec.effects.items()}


def effect_params(values: dict[str, float]) -> dict[str, float]:
    """A case's effects as the library takes them: name -> value (an integer effect as an int)."""
    return {n: int(v) if EFFECTS[n].integer else float(v) for n, v in values.items()}


def _with_values(spec: CaseSpec, values: dict[str, float]) -> CaseSpec:
    return replace(spec, effects=effect_params(values))


def measure(spec: CaseSpec, case_data: Callable[[CaseSpec], Transitions]) -> dict[str, float]:
    """lambda of each replayed effect of the case (and of the whole set, under ``"set"``) on its data
    (``case_data``: :func:`.cases.case_data`)."""
    values = _values(spec)
    if not any(n != "observation_noise" for n in values):
        return {}
    sim = make_simulator(spec.backend, spec.backend_options)
    try:
        return case_lambdas(case_data(spec), sim, TARGET, values, seed=spec.seed)
    finally:
        sim.close()


def size_case(spec: CaseSpec, case_data: Callable[[CaseSpec], Transitions]) -> tuple[CaseSpec, dict[str, Any]]:
    """The case with its effects resized towards their target lambdas (its data made by ``case_data``,
    :func:`.cases.case_data`), and a record of the sizing: the targets, the lambdas measured on the final
    data (``"set"``: the whole set's), the rounds run, the sizes as drawn and :func:`sizing_settings`."""
    drawn = _values(spec)
    values = dict(drawn)
    resizable = [n for n in spec.target_lambdas if n in values]
    noisy = spec.noise > 0 or "observation_noise" in values
    rounds, frozen = 0, set()
    lams = measure(spec, case_data)
    while noisy and rounds < ROUNDS:
        off = [n for n in resizable if n not in frozen
               and not 1 / CLOSE_ENOUGH <= spec.target_lambdas[n] / max(lams[n], 1e-12) <= CLOSE_ENOUGH]
        if not off:
            break
        before = {n: (values[n], lams[n]) for n in off}
        steps = {n: min(math.sqrt(spec.target_lambdas[n] / max(lams[n], 1e-12)), 30.0) for n in off}
        for name in off:
            nominal = EFFECTS[name].value_in(TARGET)
            values[name] = _from_offset(name, _offset(name, values[name], nominal) * steps[name], nominal)
            if values[name] == before[name][0]:
                frozen.add(name)  # at its bound or MAX_FACTOR
        spec = _with_values(spec, values)
        lams = measure(spec, case_data)
        rounds += 1
        # a larger change that raised lambda by less than the step (not its square) is where lambda levels
        # off: the change's own spread over episodes sets its SE. It goes back and stays.
        saturated = [n for n in off if n not in frozen and _step(n, before[n][0], values[n]) > 1
                     and lams[n] < before[n][1] * _step(n, before[n][0], values[n])]
        if saturated:
            for name in saturated:
                values[name] = before[name][0]
                frozen.add(name)
            spec = _with_values(spec, values)
            lams = measure(spec, case_data)
    weakest = min((lams[n] for n in lams if n != "set"), default=None)
    return spec, {"target": dict(spec.target_lambdas), "lambda": lams, "weakest_lambda": weakest,
                  "rounds": rounds, "drawn": drawn, "settings": sizing_settings()}
