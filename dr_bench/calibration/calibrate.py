"""The calibration's entry point: :func:`calibrate` and what it returns, :class:`CalibrationResult`."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from backends.registry import backend_class
from dr_bench.calibration.objectives import Objective, ReplayObjective, RolloutObjective
from dr_bench.calibration.optimizers import cmaes, droid
from dr_bench.calibration_settings import CalibrationSettings
from dr_bench.domain.parameters import MASS_PARAMETERS, DomainParameters, resolve_domain
from dr_bench.envs.hopper import FRAME_SKIP
from dr_bench.names import CALIBRATION_METHODS, CALIBRATION_MODES
from dr_bench.seeds import check_seed
from dr_bench.transitions.npz import Transitions, check_plausible

METHODS = CALIBRATION_METHODS
MODES = CALIBRATION_MODES
DEFAULT_PARAMETERS = tuple(MASS_PARAMETERS)  # torso, thigh, leg, foot mass


@dataclass
class CalibrationResult:
    """What a calibration found and what it cost."""

    parameters: dict[str, float]  # identified values of the calibrated parameters
    history: list[float]  # distance: at the start, after each update (DROID) or each generation's best (CMA-ES), at the result
    sim_steps: int  # physics steps simulated (one control step = 4)
    seconds: float  # wall time
    method: str = "droid"
    mode: str = "replay"
    backend: str = "mujoco"
    start: dict[str, float] = field(default_factory=dict)  # the calibrated parameters' start values
    start_domain: str | dict[str, float] = "source"  # the domain the other parameters come from
    evaluations: int = 0  # candidate parameter sets evaluated
    distance: float = float("nan")  # distance at the identified parameters
    settings: dict[str, Any] = field(default_factory=dict)
    trace: list[dict[str, float]] = field(default_factory=list)  # parameters per iteration
    real: dict[str, Any] = field(default_factory=dict)  # what the real data was

    def domain(self) -> dict[str, Any]:
        """The identified domain as ``dr-bench train --train-domain`` reads it (a preset plus overrides)."""
        if isinstance(self.start_domain, str):
            return {"preset": self.start_domain, **self.parameters}
        return {**dict(self.start_domain), **self.parameters}

    def as_dict(self) -> dict[str, Any]:
        return {
            "parameters": self.domain(),
            "identified": dict(self.parameters),
            "start": dict(self.start),
            "method": self.method,
            "mode": self.mode,
            "backend": self.backend,
            "distance": self.distance,
            "history": list(self.history),
            "trace": list(self.trace),
            "cost": {"sim_steps": int(self.sim_steps), "control_steps": int(self.sim_steps // FRAME_SKIP),
                     "evaluations": int(self.evaluations), "seconds": float(self.seconds)},
            "settings": dict(self.settings),
            "real": dict(self.real),
        }


def _checked_names(parameters: Sequence[str]) -> tuple[str, ...]:
    names = tuple(parameters)
    if isinstance(parameters, str) or not names:
        raise ValueError("parameters must be a non-empty sequence of domain parameter names")
    valid_names = DomainParameters.physical_names()
    for n in names:
        if n not in valid_names:
            raise ValueError(f"cannot calibrate {n!r}; calibratable parameters: {', '.join(valid_names)}")
    if len(set(names)) != len(names):
        raise ValueError(f"parameters named twice: {', '.join(names)}")
    return names


#: the least data a calibration identifies anything from: a distance over fewer transitions, or over one episode's
#: states, is a few numbers that many parameter sets match
MIN_TRANSITIONS, MIN_EPISODES = 50, 2
def check_real_data(real: Transitions) -> None:
    """Refuse data too few or too wild to identify anything from, saying why (ValueError, one line)."""
    n, episodes = len(real), len(real.episode_bounds())
    if n < MIN_TRANSITIONS or episodes < MIN_EPISODES:
        raise ValueError(f"the real data are too few to identify anything: {n} transitions in {episodes} episode(s); "
                         f"a calibration needs at least {MIN_TRANSITIONS} transitions in {MIN_EPISODES} episodes")
    check_plausible(real)


def _check_arguments(real: Transitions, backend: str, method: str, mode: str) -> None:
    if not isinstance(real, Transitions):
        raise ValueError(f"real must be Transitions (see dr_bench.transitions.npz.read_transitions), got {type(real).__name__}")
    check_real_data(real)
    backend_class(backend)  # unknown engine: a ValueError listing the valid ones
    if method not in METHODS:
        raise ValueError(f"unknown calibration method {method!r}; methods: {', '.join(METHODS)}")
    if mode not in MODES:
        raise ValueError(f"unknown calibration mode {mode!r}; modes: {', '.join(MODES)}")


def calibrate(
    real: Transitions,
    backend: str = "mujoco",
    method: str = "droid",
    mode: str = "replay",
    parameters: Sequence[str] = DEFAULT_PARAMETERS,
    start: str | Mapping[str, float] | DomainParameters = "source",
    policy: str | Path | None = None,
    settings: CalibrationSettings | Mapping[str, Any] | None = None,
    seed: int = 0,
    progress: bool = False,
    backend_options: Mapping[str, Any] | None = None,
) -> CalibrationResult:
    """Identify ``parameters`` from the real transitions, starting at ``start``.

    ``policy`` (rollout mode): a model file, ``"random"`` or ``"smooth"``; None takes the one the real
    file's meta names. ``settings``: :class:`CalibrationSettings` or a mapping of its fields.
    """
    _check_arguments(real, backend, method, mode)
    settings = CalibrationSettings.of(settings)
    names = _checked_names(parameters)
    start_domain = resolve_domain(start)
    check_seed(seed)
    t0 = time.perf_counter()
    if mode == "replay":
        objective: Objective = ReplayObjective(real, backend, settings, seed, backend_options)
    else:
        objective = RolloutObjective(real, backend, settings, policy, seed, backend_options)
    try:
        if method == "droid":
            theta, history, trace, final = droid(objective, names, start_domain, settings, progress)
        else:
            theta, history, trace, final = cmaes(objective, names, start_domain, settings, seed, progress)
    finally:
        objective.close()
    seconds = time.perf_counter() - t0
    start_record: str | dict[str, float] = start if isinstance(start, str) else start_domain.as_dict()
    meta = real.meta or {}
    return CalibrationResult(
        parameters={n: float(v) for n, v in zip(names, theta)},
        history=history, sim_steps=int(objective.sim_steps), seconds=seconds, method=method, mode=mode,
        backend=backend, start={n: float(getattr(start_domain, n)) for n in names}, start_domain=start_record,
        evaluations=int(objective.evaluations), distance=final,
        settings={**settings.as_dict(), "seed": int(seed),
                  **({"policy": getattr(objective, "policy", None), "stochastic": getattr(objective, "stochastic", None)}
                     if mode == "rollout" else {})},
        trace=[{n: float(v) for n, v in zip(names, x)} for x in trace],
        real={"transitions": len(real), "episodes": len(real.episode_bounds()), "has_state": real.has_state,
              **{k: meta[k] for k in ("backend", "policy", "episodes", "seed", "effects", "domain") if k in meta}},
    )
