"""The suite's baseline: every library effect fitted jointly, an effect named when its interval excludes
the simulator's value.

The obvious alternative to the kit's forward selection (:mod:`.search`), which no selection step can hide
behind: no choice of which effects to try, no multi-step test, no stand-in reading, no multiplicity
correction (each effect's interval is tested on its own).

1. The same data, split, fitting subsample and held-out rows as :func:`.core.diagnose` (same seed:
   :meth:`.context.Context.build`, then the fitting subsample drawn as :class:`.search.Search` draws it).
2. Every continuous effect of the library (``exclude`` removed; ``observation_noise`` is not replayed and
   is left out) is fitted jointly by bounded least squares on the one-step residual (scipy's
   ``least_squares``, trust-region reflective, in the :class:`.fit.Fitter`'s search coordinate: log for
   masses, gain and friction), started from the simulator's values.
3. ``action_delay`` is an integer: the joint fit is profiled over it, from the simulator's delay up (and
   down) until the fitting loss has risen twice in a row, as the kit's own delay fit walks; the delay of
   the lowest fitting loss is the best.
4. Gauge. A common scaling of :data:`.scaling.SCALE_INVARIANT` (link masses, damping, armature, gain) leaves
   the dynamics unchanged, so the joint fit of the whole library is not identified along it (a heavier
   torso fits as well as every other member lighter). When the library holds every member, the fit is read
   with the median member's factor taken out of all of them: that member is held at its base value (it
   gets no interval and is never named) and the others are refitted jointly from there.
5. Decision rule. The delay is present when the best delay differs from the simulator's and the joint fit
   at it predicts the held-out rows better than the joint fit at the simulator's delay by more than ``z``
   standard errors of the kit's paired comparison (:meth:`.scoring.Judge.paired`, episode-clustered, sensor
   noise cancelling). The reported fit is the one at the best delay when the delay is present, at the
   simulator's delay otherwise. A continuous effect is present when its 95 % interval
   (:func:`.fit.confidence_intervals`: episode-clustered sandwich covariance of that fit) excludes the
   simulator's value.
6. Verdict: ``no_gap`` when nothing is present, ``explained`` with the present set otherwise. The baseline
   has no ``unexplained``: it cannot tell a withheld effect's stand-in from a cause, so on a withheld case
   it names whatever the stand-in moves. It never names ``observation_noise``.

``explained`` is the share of the held-out gap the reported joint fit removes, scored as the kit scores
its candidates (:meth:`.scoring.Judge.score_all`, the noise floor from the model with the smallest held-out
residual).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.core import candidate_names, check_backend
from dr_bench.diagnosis.fit import Fit, Fitter, _Coordinate, confidence_intervals, with_values
from dr_bench.diagnosis.noise import estimate_floor
from dr_bench.diagnosis.scaling import SCALE_INVARIANT
from dr_bench.diagnosis.scoring import Judge, Scored
from dr_bench.diagnosis.summary import params
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import DomainParameters, resolve_domain
from dr_bench.rollout.replay import make_simulator
from dr_bench.transitions.npz import Transitions

METHOD = ("joint bounded least squares over the library (every continuous effect at once, trust-region "
          "reflective in the fitter's search coordinate, from the simulator's values; the integer action "
          "delay profiled); an effect is present when its 95 % episode-clustered sandwich interval excludes "
          "the simulator's value, the delay when it differs and gains significantly (paired, held out)")
#: residual evaluations one joint fit may take, about its iterations (scipy does not count the
#: finite-difference Jacobian's, one replay per effect each; the fits seen took 1 to 25)
MAX_NFEV = 50
#: least squares' relative finite-difference step: the fitter's own (0.02) gives a Jacobian too coarse for the
#: trust region on PyBullet, where a withheld torso's stand-in fit then crawls 50 iterations without converging
DIFF_STEP = 3e-3
#: least squares stops when a step is below this share of the coordinates' norm (about the fitter's step_tol,
#: which the intervals are widened by)
XTOL = 1e-4
DELAY_RISES = 2  # the delay walk stops after the fitting loss rises this many times in a row


def _order(names: Iterable[str]) -> tuple[str, ...]:
    return tuple(sorted(names, key=list(EFFECTS).index))


def joint_fit(fitter: Fitter, names: list[str], fixed: dict[str, float], start: dict[str, float] | None = None) -> Fit:
    """``names`` (continuous effects) fitted jointly by bounded least squares, ``fixed`` held, started from
    ``start``'s values (default: the fitter's base values)."""
    coords = [_Coordinate(EFFECTS[n], EFFECTS[n].value_in(fitter.base), fitter.settings) for n in names]
    lows, highs = np.array([c.low for c in coords]), np.array([c.high for c in coords])
    start = start or {}
    u0 = np.clip([c.to_u(start.get(n, c.nominal)) for n, c in zip(names, coords)], lows, highs)

    def values_of(u: np.ndarray) -> dict[str, float]:
        return {**fixed, **{n: c.to_value(float(x)) for n, c, x in zip(names, coords, u)}}

    evals = fitter.evals
    u = u0
    if names:
        u = least_squares(lambda x: np.array(fitter.residual(values_of(x))).ravel(), u0, bounds=(lows, highs),
                          method="trf", diff_step=DIFF_STEP, x_scale="jac", xtol=XTOL, ftol=1e-6, gtol=1e-8,
                          max_nfev=MAX_NFEV).x
    values = values_of(u)
    at_bound = [n for n, c, x in zip(names, coords, u) if c.at_bound(float(x))]
    key = _order(values)
    return Fit(key, {n: values[n] for n in key}, fitter.loss(fitter.residual(values)), fitter.evals - evals, at_bound)


def gauged(fitter: Fitter, fit: Fit, names: list[str]) -> tuple[Fit, dict[str, Any] | None]:
    """``fit`` read in the gauge where the common scaling no data show (:data:`.scaling.SCALE_INVARIANT`) is
    nil: every member's factor divided by the median member's, which is then held at its base value while the
    others are refitted jointly from there (the scaling leaves the residual as it was; the refit takes up
    whatever part of it an engine does not leave unchanged). The gauge is None when a member is not fitted:
    it pins the scale."""
    base = fitter.base
    members = [n for n in SCALE_INVARIANT if EFFECTS[n].value_in(base) > 0]
    if not members or not set(members) <= set(names):
        return fit, None
    logs = {n: math.log(fit.values[n] / EFFECTS[n].value_in(base)) for n in members if fit.values[n] > 0}
    if not logs:
        return fit, None
    centre = float(np.median(list(logs.values())))
    held = min(logs, key=lambda n: (abs(logs[n] - centre), list(EFFECTS).index(n)))
    k = logs[held]
    start = {n: v * math.exp(-k) if n in members else v for n, v in fit.values.items()}
    fixed = {n: v for n, v in fit.values.items() if n not in names}
    refit = joint_fit(fitter, [n for n in names if n != held], {**fixed, held: EFFECTS[held].value_in(base)}, start)
    refit.evals += fit.evals
    return refit, {"held": held, "factor": math.exp(k), "fit_loss_before": float(fit.fit_loss)}


def delay_profile(fitter: Fitter, names: list[str], nominal: int, high: int) -> dict[int, Fit]:
    """The joint fit at each delay walked from ``nominal`` up to ``high`` and down to 0, each way until the
    fitting loss has risen :data:`DELAY_RISES` times in a row."""
    fits = {nominal: joint_fit(fitter, names, {"action_delay": float(nominal)})}
    for direction, end in ((1, high), (-1, 0)):
        best, rises, k = nominal, 0, nominal + direction
        while (k <= end if direction > 0 else k >= end) and rises < DELAY_RISES:
            fits[k] = joint_fit(fitter, names, {"action_delay": float(k)})
            if fits[k].fit_loss < fits[best].fit_loss:
                best, rises = k, 0
            else:
                rises += 1
            k += direction
    return fits


def _score(ctx: Context, domain: DomainParameters, fit: Fit | None) -> Scored:
    """A model's held-out residual and predictions (None: the simulator as given)."""
    pred = ctx.replayer.predict(domain if fit is None else with_values(domain, fit.values), ctx.held)
    return Scored(fit, (pred - ctx.data.target[ctx.held]) / ctx.data.scale, pred)


def _excludes(interval: tuple[float, float] | None, nominal: float) -> bool:
    return interval is not None and not interval[0] <= nominal <= interval[1]


def _delay_fits(fitter: Fitter, names: list[str], continuous: list[str],
                base: DomainParameters) -> tuple[dict[int, Fit], int]:
    """The joint fit at each delay of the profile, and the simulator's delay; where the delay is withheld, only
    the fit at the simulator's (no fitted value)."""
    nominal_delay = int(EFFECTS["action_delay"].value_in(base))
    if "action_delay" in names:
        return delay_profile(fitter, continuous, nominal_delay, int(EFFECTS["action_delay"].bounds[1])), nominal_delay
    return {nominal_delay: joint_fit(fitter, continuous, {})}, nominal_delay


def _test_delay(ctx: Context, cfg: DiagnosisConfig, base: DomainParameters, fits: dict[int, Fit],
                nominal_delay: int) -> tuple[dict[str, Any], Scored, Judge]:
    """Whether the best-fitting delay beats the simulator's by the paired held-out test: the delay record, the
    simulator's own score and the judge (its noise floor from the better of the three models)."""
    best_delay = min(fits, key=lambda k: (fits[k].fit_loss, abs(k - nominal_delay)))
    nominal = _score(ctx, base, None)
    at_nominal = _score(ctx, base, fits[nominal_delay])
    at_best = _score(ctx, base, fits[best_delay]) if best_delay != nominal_delay else at_nominal
    better = min((nominal, at_nominal, at_best), key=lambda m: float(np.sum(m.resid**2)))
    judge = Judge(ctx, estimate_floor(ctx, better.effects, with_values(base, better.fit.values) if better.fit
                                      else base, better.resid, better.pred))
    gain, se = judge.paired(at_nominal, at_best) if at_best is not at_nominal else (0.0, 0.0)
    delay_present = best_delay != nominal_delay and gain > cfg.z * se
    delay = {"best": best_delay, "nominal": nominal_delay, "present": delay_present, "gain": float(gain),
             "se": float(se), "z": cfg.z, "fit_loss": {str(k): float(fits[k].fit_loss) for k in sorted(fits)}}
    return delay, nominal, judge


def joint_fit_baseline(real: Transitions, backend: str, domain: str | Mapping[str, float] | DomainParameters = "target",
                       exclude: str | Iterable[str] | None = None, backend_options: Mapping[str, Any] | None = None,
                       seed: int = 0, config: DiagnosisConfig | None = None) -> dict[str, Any]:
    """The suite's baseline on ``real`` (see the module's docstring): a report-shaped dict that
    :func:`dr_bench.diagnosis.suite.cases.score_case` scores as it scores the kit's report.

    ``candidates``: the named set (when one is), its params the joint fit's values, then the whole library
    fit; both carry the joint fit's ``explained``. ``intervals``: every continuous effect's 95 % interval (but
    the gauge's held member, ``scale_gauge``); ``values``: every fitted value; ``delay``: the profile's fitting
    losses and the paired test."""
    cfg = config or DiagnosisConfig()
    t0 = time.perf_counter()
    names = candidate_names(None, exclude)
    continuous = [n for n in names if n not in ("action_delay", "observation_noise")]
    if not continuous and "action_delay" not in names:
        raise ValueError("the baseline fits replayed effects; the library left has none: " + ", ".join(names))
    base = resolve_domain(domain)
    sim = make_simulator(backend, dict(backend_options or {}), cfg.threads)
    try:
        check_backend(sim, real)
        ctx = Context.build(real, sim, base, names, cfg, seed)
        n_fit = cfg.fit_rows if ctx.replayer.batched else cfg.fit_rows_unbatched
        rng = np.random.default_rng(ctx.seed)  # the kit's search draws its fitting subsample first, so
        fit_sub = np.sort(rng.choice(ctx.fit_rows, min(n_fit, len(ctx.fit_rows)), replace=False))  # the same rows
        fitter = Fitter(ctx.replayer, ctx.data, base, fit_sub, cfg.fit)
        fits, nominal_delay = _delay_fits(fitter, names, continuous, base)
        delay, nominal, judge = _test_delay(ctx, cfg, base, fits, nominal_delay)
        fit, gauge = gauged(fitter, fits[delay["best"] if delay["present"] else nominal_delay], continuous)
        model = _score(ctx, base, fit)
        # the gauge's held member is at its base value: left out, its flat direction leaves the Jacobian
        held = gauge["held"] if gauge else None
        intervals = confidence_intervals(fitter, {n: v for n, v in fit.values.items() if n != held},
                                         ctx.data.unit[fit_sub])
        present = [n for n in continuous if _excludes(intervals.get(n), EFFECTS[n].value_in(base))]
        if delay["present"]:
            present.append("action_delay")
        present = list(_order(present))
        judge.score_all({(): nominal, fit.effects: model})
        out = _report(fit, present, float(model.stats.explained), intervals, base)
        out.update(delay=delay, library=names, scale_gauge=gauge, fit_subsample=len(fit_sub),
                   heldout_transitions=len(ctx.held), replays=int(fitter.evals),
                   replayed_transitions=int(ctx.replayer.control_steps))
    finally:
        sim.close()
    out.update(total_s=float(time.perf_counter() - t0), method=METHOD)
    return out


def _report(fit: Fit, present: list[str], explained: float, intervals: dict[str, tuple[float, float]],
            base: DomainParameters) -> dict[str, Any]:
    """The report's verdict, candidates (the named set, then the whole library fit), intervals and values."""
    named = Fit(tuple(present), {n: fit.values[n] for n in present}, fit.fit_loss, fit.evals,
                [n for n in fit.at_bound if n in present])
    candidates = [{"effects": list(f.effects), "params": params(f), "explained": explained,
                   "at_bound": list(f.at_bound)} for f in ([named] if present else []) + [fit]]
    return {
        "verdict": {"status": "explained" if present else "no_gap", "effects": present,
                    "explained": explained if present else 0.0},
        "candidates": candidates,
        "intervals": {n: [float(lo), float(hi)] for n, (lo, hi) in intervals.items()},
        "values": {n: (int(round(v)) if EFFECTS[n].integer else float(v)) for n, v in fit.values.items()},
        "nominal": {n: EFFECTS[n].value_in(base) for n in fit.values},
    }
