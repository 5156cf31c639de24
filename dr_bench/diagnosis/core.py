"""The diagnosis: where the simulator departs from the data, which effect causes it, how far it shrinks.

:func:`diagnose` gives the report as a JSON-able dict; :func:`run_diagnosis` gives it typed
(:class:`dr_bench.diagnosis.report.Report`) with what plots and recordings need besides it.

Method (the report's ``method`` key says the same):

1. Split the episodes into a fitting part (70 %) and a held-out part (30 %).
2. Replay every row once in the simulator from its recorded state (batched), with the recorded action
   (for ``action_delay`` the action ``steps`` rows earlier, zeros before); the residual of each next
   observation is divided by that signal's spread in the data.
3. Fit every candidate effect on a subsample of the fitting rows (grid, then Gauss-Newton steps), and
   every group of effects (``link_masses``: the four masses) jointly.
4. Score everything on the held-out rows against the data's noise floor (:mod:`.noise`): the gap is
   the mean squared standardized residual above the floor; a candidate's ``explained`` is the share of
   the nominal gap it removes.
5. Forward selection: from the best single candidate, add the effect (or group) that most improves
   the held-out fit, refitting the whole set jointly, while the improvement is significant (a paired
   comparison on the held-out rows, where sensor noise cancels) and removes a share of what the set
   leaves; every step is in the report's ``selection``.
6. Multi-step test (:mod:`.multistep`): the best candidates are refitted on the open-loop error after
   2 to 4 steps (free of the bias sensor noise gives a one-step fit) and replayed from held-out states
   for 4, 8 and 16 steps; a model passes when no horizon shows an error significantly above a noise
   floor simulated from that model. An effect's error grows over the horizon, sensor noise does not.
   A candidate that passes may still grow there: an effect whose addition predicts the horizon
   significantly better (paired) and removes a material share of the simulator's excess joins the set.
7. Verdict: ``no_gap`` when no gap is detected; ``explained`` when a candidate passes the multi-step
   test and, where the one-step gap stands above the floor's uncertainty, removes it overall and on
   every signal that carries it, down to the floor, with no fitted value at a search bound (where the
   one-step gap hides in that uncertainty, the multi-step test must show the gap for the simulator as
   given; where only the multi-step test sees a gap, the cause must gain there by ``multistep_name_z``
   SE); ``unexplained`` otherwise (the best candidate is named as a stand-in, with what it leaves).
"""


from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from backends.base import PhysicsBackend
from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.horizon import horizon
from dr_bench.diagnosis.limits import detection_limits
from dr_bench.diagnosis.report import Report, Timing
from dr_bench.diagnosis.returns import load_policy, return_gap
from dr_bench.diagnosis.search import Search
from dr_bench.diagnosis.summary import build_report
from dr_bench.domain.effects import EFFECTS, get_effect
from dr_bench.domain.parameters import DomainParameters, resolve_domain
from dr_bench.rollout.replay import make_simulator
from dr_bench.transitions.npz import Transitions, check_plausible, read_transitions

#: the method as the report states it: this module's docstring from "Method" on
METHOD = __doc__.split("Method (the report's ``method`` key says the same):")[1].strip()


def _names(arg: str | Iterable[str] | None) -> list[str] | None:
    if arg is None:
        return None
    if isinstance(arg, str):
        arg = [a for a in arg.split(",")]
    names = [a.strip() for a in arg if a and a.strip()]
    for name in names:
        get_effect(name)
    return names


def candidate_names(effects: str | Iterable[str] | None = None, exclude: str | Iterable[str] | None = None) -> list[str]:
    """The candidate library after ``effects`` (a subset) and ``exclude``; ValueError if none is left."""
    chosen = _names(effects)
    excluded = set(_names(exclude) or [])
    names = [n for n in (chosen if chosen else EFFECTS) if n not in excluded]
    names = list(dict.fromkeys(names))
    if not names:
        raise ValueError("no candidate effect left after effects/exclude; library: " + ", ".join(EFFECTS))
    return names


def check_backend(backend: PhysicsBackend, real: Transitions) -> None:
    """Refuse an engine whose robot does not match the data's observations and controls."""
    n_obs = 2 * len(backend.joint_names) - 1
    if n_obs != real.observations.shape[1] or len(backend.actuated_joints) != real.actions.shape[1]:
        raise ValueError(
            f"backend {backend.name} gives observations of size {n_obs} and {len(backend.actuated_joints)} "
            f"controls; the data has {real.observations.shape[1]} and {real.actions.shape[1]}"
        )


@dataclass
class Diagnosis:
    """A finished diagnosis: the typed report, the context it ran in (data, split, replayer: what plots
    and recordings need) and the values of the effects the gap is shown after. Close it (or use it as a
    context manager) to release a simulator it made."""

    report: Report
    context: Context
    after_values: dict[str, float]
    owns_simulator: bool = False

    def close(self) -> None:
        if self.owns_simulator:
            self.context.sim.close()
            self.owns_simulator = False

    def __enter__(self) -> Diagnosis:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _simulator(backend: str | PhysicsBackend, options: Mapping[str, Any], threads: int | None) -> PhysicsBackend:
    if not isinstance(backend, str):
        return backend
    try:
        return make_simulator(backend, options, threads)
    except TypeError as exc:
        raise ValueError(f"backend {backend} does not take the options {dict(options)}: {exc}") from None


def _diagnose(sim: PhysicsBackend, real: Transitions, domain: DomainParameters, names: list[str],
              cfg: DiagnosisConfig, seed: int, options: Mapping[str, Any],
              progress: Callable[[int], None] | None = None) -> tuple[Report, Context, dict[str, float]]:
    """Steps 1 to 7 of the method, the horizon and the report (without the return gap)."""
    check_backend(sim, real)
    t0 = time.perf_counter()
    ctx = Context.build(real, sim, domain, names, cfg, seed)
    ctx.replayer.on_steps = progress
    outcome = Search(ctx).run()
    t_fit_done = time.perf_counter()
    points = horizon(ctx, outcome.after_model)
    sim_seconds = ctx.replayer.sim_seconds + ctx.phase_seconds
    total = time.perf_counter() - t0
    timing = Timing(total_s=total, simulation_s=sim_seconds, fitting_s=total - sim_seconds,
                    diagnosis_before_horizon_s=t_fit_done - t0,
                    replayed_transitions=int(ctx.replayer.control_steps), batched_engine=bool(ctx.replayer.batched))
    report = build_report(ctx, outcome, points, timing, METHOD,
                          {k: v for k, v in options.items() if k != "threads"})
    t_limits = time.perf_counter()
    report.detection_limits, timing.detection_limits_transitions = detection_limits(ctx, outcome)
    timing.detection_limits_s = time.perf_counter() - t_limits
    after_values: dict[str, float] = {}
    for cand in report.candidates:
        if cand.effects == report.gap.after_effects:
            after_values = dict(cand.params)
    return report, ctx, after_values


def run_diagnosis(
    real: Transitions | str | os.PathLike[str],
    backend: str | PhysicsBackend = "mujoco",
    domain: str | Mapping[str, float] | DomainParameters = "target",
    effects: str | Iterable[str] | None = None,
    exclude: str | Iterable[str] | None = None,
    policy: str | os.PathLike[str] | None = None,
    backend_options: Mapping[str, Any] | None = None,
    seed: int = 0,
    config: DiagnosisConfig | None = None,
    keep_simulator: bool = False,
    trust_model: bool = False,
    progress: Callable[[int], None] | None = None,
) -> Diagnosis:
    """Diagnose the gap between ``real`` transitions and a simulator (a backend and a domain).

    ``effects`` restricts the candidate library, ``exclude`` removes effects from it; ``policy`` (a
    saved model, or an SB3 zip or rl-zoo3 folder; ``trust_model`` lets its pickled parts be read) adds the
    return gap. ``backend``: an engine's name (the simulator is made here and
    closed unless ``keep_simulator``, when :meth:`Diagnosis.close` closes it) or a backend instance.
    ``progress`` is called with the control steps of each replay (e.g. a progress bar's ``update``).
    """
    cfg = config or DiagnosisConfig()
    if not isinstance(real, Transitions):
        real = read_transitions(real)
    check_plausible(real)
    names = candidate_names(effects, exclude)
    sim_domain = resolve_domain(domain)
    if policy is not None and not Path(policy).exists():
        raise ValueError(f"policy model {policy} does not exist")
    options = dict(backend_options or {})
    sim = _simulator(backend, options, cfg.threads)
    owns = isinstance(backend, str)
    try:
        agent = load_policy(policy, sim.name, sim_domain, options, trust_model) if policy is not None else None
        report, ctx, after_values = _diagnose(sim, real, sim_domain, names, cfg, seed, options, progress)
        if agent is not None:
            t = time.perf_counter()
            report.return_gap = return_gap(real, agent, sim.name, sim_domain, after_values, options, cfg, seed)
            report.timing.return_gap_s = time.perf_counter() - t
    except BaseException:
        if owns:
            sim.close()
        raise
    diagnosis = Diagnosis(report, ctx, after_values, owns_simulator=owns)
    if not keep_simulator:
        diagnosis.close()
    return diagnosis


def diagnose(
    real: Transitions | str | os.PathLike[str],
    backend: str | PhysicsBackend = "mujoco",
    domain: str | Mapping[str, float] | DomainParameters = "target",
    effects: str | Iterable[str] | None = None,
    exclude: str | Iterable[str] | None = None,
    policy: str | os.PathLike[str] | None = None,
    backend_options: Mapping[str, Any] | None = None,
    seed: int = 0,
    config: DiagnosisConfig | None = None,
    trust_model: bool = False,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """:func:`run_diagnosis`'s report as a JSON-able dict (see :data:`dr_bench.diagnosis.REPORT_SCHEMA`)."""
    return run_diagnosis(real, backend, domain, effects, exclude, policy, backend_options, seed, config,
                         trust_model=trust_model, progress=progress).report.to_dict()
