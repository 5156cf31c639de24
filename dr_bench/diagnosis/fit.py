"""Fitting candidate effects to the one-step residual: a coarse grid, then Gauss-Newton steps.

Each physical effect has one parameter, searched in a transformed coordinate (log for masses, gain and
friction, linear for damping and armature) within the effect's bounds. The coarse grid brackets the
minimum of the fitting loss (mean squared standardized residual over the fitting rows); then secant
Gauss-Newton steps on the residual vector, kept inside the bracket, refine it (a bounded 1-D search
that converges in a few replays because the residual is nearly linear in the parameter near the
optimum). ``action_delay`` is an integer: delays 1, 2, ... until the loss has risen twice in a row.
Sets (forward selection, :mod:`.search`): an added effect is fitted (grid and Gauss-Newton) with the
set's effects held at their fits, then all take joint Gauss-Newton steps with step halving, from a
finite-difference Jacobian that Broyden updates carry from step to step (a fresh one only where an
updated one finds no better point).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dr_bench.diagnosis.config import FitSettings
from dr_bench.diagnosis.data import Dataset
from dr_bench.domain.effects import EFFECTS, Effect
from dr_bench.domain.parameters import DomainParameters
from dr_bench.rollout.replay import Replayer, replayed_key

LOG_EFFECTS = {"torso_mass", "thigh_mass", "leg_mass", "foot_mass", "actuator_gain", "ground_friction"}


@dataclass
class Fit:
    """A fitted candidate: a set of effects with their values."""

    effects: tuple[str, ...]
    values: dict[str, float]
    fit_loss: float
    evals: int = 0
    at_bound: list[str] = field(default_factory=list)


def with_values(base: DomainParameters, values: dict[str, float]) -> DomainParameters:
    """The domain with effects set (observation_noise is not replayed: it is left as it is)."""
    domain = base
    for name, value in values.items():
        effect = EFFECTS[name]
        if name == "observation_noise":
            continue
        domain = effect.apply(domain, int(round(value)) if effect.integer else value)
    return domain


def moved(name: str, value: float, base: DomainParameters, tol: float = 0.01) -> bool:
    """Whether a fitted value differs from the base domain's (by more than ``tol`` in the search
    coordinate: relative for log effects)."""
    effect = EFFECTS[name]
    if name == "observation_noise":
        return value > 0
    nominal = effect.value_in(base)
    if effect.integer:
        return int(round(value)) != int(nominal)
    if name in LOG_EFFECTS and nominal > 0 and value > 0:
        return abs(math.log(value / nominal)) > tol
    return abs(value - nominal) > tol * max(1.0, abs(nominal))


class _Coordinate:
    """The search coordinate of one effect: u = log(value) or value, within the bounds."""

    def __init__(self, effect: Effect, nominal: float, settings: FitSettings) -> None:
        self.effect, self.log, self.settings = effect, effect.name in LOG_EFFECTS, settings
        low, high = effect.bounds
        self.low, self.high = self.to_u(low), self.to_u(high)
        self.nominal = nominal

    def to_u(self, value: float) -> float:
        return math.log(value) if self.log else float(value)

    def to_value(self, u: float) -> float:
        value = math.exp(u) if self.log else u
        low, high = self.effect.bounds
        return float(min(max(value, low), high))

    def grid(self) -> list[float]:
        if self.log:
            values = [self.nominal * f for f in self.settings.grid_factors]
        elif self.nominal > 0:
            values = [self.nominal * f for f in self.settings.linear_grid]
        else:
            low, high = self.effect.bounds
            values = list(np.linspace(low, high / 4, len(self.settings.linear_grid)))
        low, high = self.effect.bounds
        clipped = sorted({min(max(v, low), high) for v in values})
        return [self.to_u(v) for v in clipped]

    def at_bound(self, u: float) -> bool:
        return min(u - self.low, self.high - u) <= self.settings.bound_margin * (self.high - self.low)


def _tolerance(coord: _Coordinate, u: float) -> float:
    """The smallest step Gauss-Newton takes in ``coord`` at ``u`` (relative for log effects)."""
    tol = coord.settings.step_tol
    return tol if coord.log else tol * max(1.0, abs(u))


def residual(replayer: Replayer, data: Dataset, domain: DomainParameters, rows: np.ndarray) -> np.ndarray:
    """Standardized one-step residual of the rows: (prediction - recorded next observation) / spread."""
    return (replayer.predict(domain, rows) - data.target[rows]) / data.scale


class Fitter:
    """Fits effects on the fitting rows of a dataset, in one simulator around a base domain."""

    def __init__(self, replayer: Replayer, data: Dataset, base: DomainParameters, rows: np.ndarray,
                 settings: FitSettings = FitSettings()) -> None:
        self.replayer, self.data, self.base, self.rows, self.settings = replayer, data, base, rows, settings
        self.evals = 0  # replays run (a residual met again is not replayed)
        self._memo: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._base_key = replayed_key(base)

    def residual(self, values: dict[str, float]) -> np.ndarray:
        """The residual of the rows with the effects at ``values`` (read-only: the last
        ``settings.memo_size`` are kept, since fits of nested sets meet the same domains again, often as values
        that differ only by an effect held at the base's own value)."""
        key = replayed_key(with_values(self.base, values))
        if key in self._memo:
            self._memo.move_to_end(key)
            return self._memo[key]
        self.evals += 1
        r = self._replay(values)
        r.setflags(write=False)
        self._memo[key] = r
        if len(self._memo) > self.settings.memo_size:  # the oldest goes, but never the simulator as given
            oldest = next(k for k in self._memo if k != self._base_key)
            del self._memo[oldest]
        return r

    def _replay(self, values: dict[str, float]) -> np.ndarray:
        return residual(self.replayer, self.data, with_values(self.base, values), self.rows)

    @staticmethod
    def loss(r: np.ndarray) -> float:
        return float(np.mean(r**2))

    # --------------------------------------------------------------------------------- singles
    def fit_single(self, name: str, fixed: dict[str, float] | None = None) -> Fit:
        """Fit one effect (with other effects held at ``fixed`` values): grid, then Gauss-Newton."""
        fixed = dict(fixed or {})
        if name == "action_delay":
            return self._fit_delay(fixed)
        effect = EFFECTS[name]
        coord = _Coordinate(effect, effect.value_in(self.base), self.settings)
        start = self.evals
        nominal_u = coord.to_u(coord.nominal) if (coord.nominal > 0 or not coord.log) else None
        points: dict[float, tuple[float, np.ndarray]] = {}
        for u in coord.grid():
            if nominal_u is not None and abs(u - nominal_u) < 1e-12 and not fixed:
                r = self.residual({})
            else:
                r = self.residual({**fixed, name: coord.to_value(u)})
            points[u] = (self.loss(r), r)
        us = sorted(points)
        best = min(us, key=lambda u: points[u][0])
        k = us.index(best)
        lo = us[k - 1] if k > 0 else coord.low
        hi = us[k + 1] if k < len(us) - 1 else coord.high
        u_best = self._refine_1d(name, coord, points, best, lo, hi, fixed)
        values = {**fixed, name: coord.to_value(u_best)}
        order = tuple(sorted(values, key=list(EFFECTS).index))
        return Fit(order, {n: values[n] for n in order}, points[u_best][0], self.evals - start,
                   [name] if coord.at_bound(u_best) else [])

    def _refine_1d(self, name: str, coord: _Coordinate, points: dict, u_best: float, lo: float, hi: float,
                   fixed: dict[str, float] | None = None) -> float:
        """Secant Gauss-Newton steps on the residual vector within [lo, hi]; ``points`` is updated."""
        fixed = fixed or {}
        tol = _tolerance(coord, u_best)
        for _ in range(self.settings.gn_steps):
            others = [u for u in points if u != u_best]
            if not others:
                break
            u_other = min(others, key=lambda u: abs(u - u_best))
            r_best, r_other = points[u_best][1], points[u_other][1]
            jac = (r_best - r_other) / (u_best - u_other)
            jj = float(np.sum(jac * jac))
            if jj <= 0:
                break
            step = -float(np.sum(jac * r_best)) / jj
            u_new = min(max(u_best + step, lo), hi)
            if abs(u_new - u_best) < tol:
                break
            improved = False
            for _halving in range(2):
                r = self.residual({**fixed, name: coord.to_value(u_new)})
                points[u_new] = (self.loss(r), r)
                if points[u_new][0] < points[u_best][0]:
                    u_best, improved = u_new, True
                    break
                u_new = 0.5 * (u_new + u_best)
            if not improved:
                break
        return u_best

    def _fit_delay(self, fixed: dict[str, float] | None = None) -> Fit:
        effect = EFFECTS["action_delay"]
        fixed = dict(fixed or {})
        start = self.evals
        nominal = int(effect.value_in(self.base))
        high = int(effect.bounds[1])
        losses = {nominal: self.loss(self.residual(dict(fixed)))}
        best, rises = nominal, 0
        for k in range(nominal + 1, high + 1):
            losses[k] = self.loss(self.residual({**fixed, "action_delay": k}))
            if losses[k] < losses[best]:
                best, rises = k, 0
            else:
                rises += 1
                if rises >= 2:
                    break
        at_bound = ["action_delay"] if best == high else []
        values = {**fixed, "action_delay": float(best)}
        order = tuple(sorted(values, key=list(EFFECTS).index))
        return Fit(order, {n: values[n] for n in order}, losses[best], self.evals - start, at_bound)

    # ------------------------------------------------------------------------------------ sets
    def screen_partners(self, first: Fit, others: list[Fit]) -> list[float]:
        """For each other effect, the loss decrease one Gauss-Newton step from its nominal value would
        give with ``first`` held at its fit (one probe replay per effect; a delay is probed one step up)."""
        r0 = self.residual(dict(first.values))
        loss0 = self.loss(r0)
        gains = []
        for other in others:
            (name,) = other.effects
            effect = EFFECTS[name]
            if name in first.values:
                gains.append(0.0)
                continue
            if name == "action_delay":
                probe = self.residual({**first.values, name: effect.value_in(self.base) + 1})
                gains.append(max(0.0, loss0 - self.loss(probe)))
                continue
            coord = _Coordinate(effect, effect.value_in(self.base), self.settings)
            u0 = coord.to_u(coord.nominal) if (coord.nominal > 0 or not coord.log) else coord.low
            h = 0.1 if coord.log else 0.1 * max(1.0, abs(u0))
            u1 = u0 + h if u0 + h <= coord.high else u0 - h
            jac = (self.residual({**first.values, name: coord.to_value(u1)}) - r0) / (u1 - u0)
            jj = float(np.sum(jac * jac))
            gains.append(float(np.sum(jac * r0)) ** 2 / jj / r0.size if jj > 0 else 0.0)
        return gains

    def fit_set(self, base: Fit | None, added: tuple[str, ...]) -> Fit:
        """Fit ``added`` (one effect or a group) on top of ``base``'s effects, then all of them jointly.

        Each added effect is first fitted alone (grid and Gauss-Newton) with the others held, so a value
        pushed to a bound by another effect does not trap the joint fit; then Gauss-Newton steps on every
        continuous effect of the set at once, with step halving and a Broyden-updated Jacobian. An
        integer delay stays where the 1-D fits put it."""
        start = self.evals
        values = dict(base.values) if base is not None else {}
        values.pop("observation_noise", None)  # modelled, not replayed (see the search)
        inner: Fit | None = None
        for name in added:
            inner = self.fit_single(name, fixed={k: v for k, v in values.items() if k != name})
            values[name] = inner.values[name]
        continuous = [n for n in values if n != "action_delay"]
        if len(continuous) >= 2:
            fit = self._joint_gauss_newton(values, continuous)
        else:
            fit = inner
        fit.evals = self.evals - start
        return fit

    def refit(self, names: tuple[str, ...], start: dict[str, float]) -> Fit:
        """Fit the effects ``names`` jointly, starting from ``start``'s values (an effect dropped from a set:
        the others take up what they can of its share)."""
        start_evals = self.evals
        values = {n: start[n] for n in names if n != "observation_noise"}
        continuous = [n for n in values if n != "action_delay"]
        if len(continuous) >= 2:
            fit = self._joint_gauss_newton(values, continuous)
        elif continuous:
            fit = self.fit_single(continuous[0], fixed={k: v for k, v in values.items() if k != continuous[0]})
        else:
            fit = self._fit_delay()
        fit.evals = self.evals - start_evals
        return fit

    def _joint_gauss_newton(self, values: dict[str, float], names: list[str]) -> Fit:
        """Gauss-Newton steps on ``names`` together (the others held), in the search coordinates."""
        coords = [_Coordinate(EFFECTS[n], EFFECTS[n].value_in(self.base), self.settings) for n in names]
        u = np.array([c.to_u(values[n]) for c, n in zip(coords, names)])
        lows, highs = np.array([c.low for c in coords]), np.array([c.high for c in coords])

        def values_of(x: np.ndarray) -> dict[str, float]:
            return {**values, **{n: c.to_value(float(xi)) for n, c, xi in zip(names, coords, x)}}

        r = self.residual(values_of(u))
        loss = self.loss(r)
        jac, fresh = None, False
        for _ in range(self.settings.set_gn_steps):
            if jac is None:
                jac, fresh = fd_jacobian(self.residual, values_of, u, r, highs, self.settings.fd_step), True
            step = -np.linalg.solve(jac.T @ jac + 1e-9 * np.eye(len(names)), jac.T @ r.ravel())
            improved = False
            for _halving in range(3):
                x = np.clip(u + step, lows, highs)
                r_new = self.residual(values_of(x))
                if self.loss(r_new) < loss:
                    improved = True
                    break
                step = step / 2
            if not improved:
                if fresh:
                    break
                jac = None  # the updated Jacobian led nowhere: the next step takes a fresh one
                continue
            # Broyden's rank-one update (Broyden 1965, "A class of methods for solving nonlinear
            # simultaneous equations"): the next step reuses the Jacobian, k replays fewer
            s_u, y = x - u, (r_new - r).ravel()
            jac = jac + np.outer(y - jac @ s_u, s_u) / max(float(s_u @ s_u), 1e-300)
            u, r, loss, fresh = x, r_new, self.loss(r_new), False
            if np.max(np.abs(step)) < self.settings.step_tol:
                break
        final = values_of(u)
        order = tuple(sorted(final, key=list(EFFECTS).index))
        at_bound = [n for n, c, x in zip(names, coords, u) if c.at_bound(float(x))]
        if "action_delay" in final and int(round(final["action_delay"])) >= int(EFFECTS["action_delay"].bounds[1]):
            at_bound.append("action_delay")
        return Fit(order, {n: final[n] for n in order}, loss, 0, at_bound)


def fd_jacobian(residual: Callable[[dict[str, float]], np.ndarray], values_of: Callable[[np.ndarray], dict[str, float]],
                u: np.ndarray, r: np.ndarray, highs: np.ndarray, step: float) -> np.ndarray:
    """Forward-difference Jacobian [r.size, len(u)] of ``residual`` in the search coordinates at ``u``, where
    it is ``r`` (one replay per column of ``step``; a column steps down where stepping up would pass ``highs``)."""
    jac = np.empty((r.size, len(u)))
    for i in range(len(u)):
        x = u.copy()
        x[i] = x[i] + step if x[i] + step <= highs[i] else x[i] - step
        jac[:, i] = ((residual(values_of(x)) - r) / (x[i] - u[i])).ravel()
    return jac


def _cluster_sums(x: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Sums of the rows of ``x`` [n, k] within each group: [groups, k]."""
    _, index = np.unique(groups, return_inverse=True)
    out = np.zeros((index.max() + 1, x.shape[1]))
    np.add.at(out, index, x)
    return out


def confidence_intervals(fitter: Fitter, values: dict[str, float], groups: np.ndarray,
                         z: float | None = None) -> dict[str, tuple[float, float]]:
    """Intervals (95 %: ``z`` defaults to the fitter's ``interval_z``) of the fitted continuous effects in
    ``values``, from the Gauss-Newton linearization at the fit with the episode-clustered sandwich covariance
    (the one-step residuals of an episode are correlated; Cameron & Miller 2015, "A practitioner's guide to
    cluster-robust inference", eq. 11, with the G/(G-1) factor). ``groups``: the episode of each of the
    fitter's rows. Computed in the search coordinate (log for masses, gain and friction: intervals are then
    multiplicative) and clipped to the effect's bounds. An integer delay and the observation noise get none. k
    replays for k effects.

    They cover the fit's sampling error, not a bias: sensor noise on the recorded start states biases the
    fit itself (errors in variables), and so would an engine that replays a recorded state inexactly."""
    names = [n for n in values if n not in ("action_delay", "observation_noise")]
    if not names or len(np.unique(groups)) < 2:
        return {}
    z = fitter.settings.interval_z if z is None else z
    coords = [_Coordinate(EFFECTS[n], EFFECTS[n].value_in(fitter.base), fitter.settings) for n in names]
    u = np.array([c.to_u(values[n]) for c, n in zip(coords, names)])
    r = fitter.residual(values)  # [rows, 11]

    def values_of(x: np.ndarray) -> dict[str, float]:  # the stepped coordinate only: the others stay as given
        return {**values, **{n: c.to_value(float(xi)) for n, c, xi, ui in zip(names, coords, x, u) if xi != ui}}

    highs = np.array([c.high for c in coords])
    flat = fd_jacobian(fitter.residual, values_of, u, r, highs, fitter.settings.fd_step)
    jac = flat.reshape(*r.shape, len(names))
    bread = np.linalg.pinv(flat.T @ flat)
    scores = _cluster_sums(np.einsum("rsk,rs->rk", jac, r), groups)  # per-episode J' r
    n_groups = len(scores)
    cov = bread @ (scores.T @ scores) @ bread * n_groups / (n_groups - 1)
    # widened by the fit's stopping tolerance: Gauss-Newton stops once a step is below it, so on clean data
    # the optimizer's error, not the data's, is what an interval must cover
    half = z * np.sqrt(np.clip(np.diag(cov), 0.0, None)) + np.array([_tolerance(c, ui) for c, ui in zip(coords, u)])
    return {n: (c.to_value(float(ui - h)), c.to_value(float(ui + h)))
            for n, c, ui, h in zip(names, coords, u, half)}
