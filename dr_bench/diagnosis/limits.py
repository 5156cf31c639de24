"""Detection limits: for each effect of the library that the verdict does not name, the smallest change of
its parameter these data would have shown.

"Would have shown" is lambda = ``DiagnosisConfig.detection_lambda`` (:mod:`.power`: the expected squared
t-statistic of the oracle's paired test on the held-out rows, with the diagnosis' clustered SE). The
change is taken from a reference model R: the verdict's cause, fitted (``explained``), or the simulator as
given (``no_gap``, ``unexplained``: no model is accepted then). R's held-out residual r_R stands for the
data's noise.

A continuous effect, at x_0 in R, is moved in the fit's search coordinate u (:mod:`.fit`: log for masses,
gain and friction, linear for damping and armature). A probe gives the change of the predictions per unit
of u, D_1: the search's fit of that effect alone, already scored on the held-out rows (the secant from
the simulator as given to it), where it moved the value by 1e-3 to 0.7 in u; else one replay of the
held-out rows at u_0 + h (h: the fit's finite-difference step). The
predictions are linear in a small change, so a change xi in u has D = xi D_1, and lambda(xi) is the
closed form of :class:`.power.PairedLine` (no replay): it grows as xi^2 while noise sets the SE, so
xi_10 = h sqrt(10 / lambda(h)) there, and levels off where the change's own spread over episodes does.

The smallest |xi| with lambda = 10, within the effect's search bounds, is the limit each way (none where
the bound comes first). One replay checks it, up (down where no change up to the bound shows):
``lambda_at_change`` is lambda replayed there, not linearized. Where that is off 10 by more than a factor
1.5 (PyBullet's contacts make the change of the predictions rough: lambda need not even grow steadily
with the change), the next change is interpolated (log-log) in the tightest bracket of 10 that the
replays give, or else solved again on the secant from R through the last replay, and replayed, at most
twice; the replayed change nearest lambda = 10 is reported. The other way is solved on the secant
through that replay, which is nearer the limit's size than the probe (``replayed`` says which way is
which). Where lambda reaches 10 already at |xi| = 1e-9 (noise-free data: only the change's own spread
sets the SE), the search stops there and the limit is at most that.

The action delay changes by whole steps: R's delay minus and plus 1, 2 and 3 steps, until lambda
reaches 10 (none beyond). The observation noise gets no limit: it changes no prediction (it is part of
the noise floor).

Cost: 1 or 2 replays of the held-out rows per continuous effect (up to 2 more where refined) and one
per delay step tried, batched into one engine call per stage where the engine batches.
"""

from __future__ import annotations

import math

import numpy as np

from dr_bench.diagnosis.config import LimitsSettings
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import LOG_EFFECTS, with_values
from dr_bench.diagnosis.outcome import Outcome
from dr_bench.diagnosis.power import PairedLine, line_lambda, paired_lines
from dr_bench.diagnosis.report import DetectionLimit
from dr_bench.diagnosis.scoring import Scored
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import DomainParameters


class _Line:
    """One continuous effect's coordinate around the reference: u = log(x) or x, within its bounds."""

    def __init__(self, name: str, x0: float, fd_step: float) -> None:
        self.name, self.log, self.fd_step = name, name in LOG_EFFECTS, fd_step
        self.low, self.high = (self.u(b) for b in EFFECTS[name].bounds)
        self.u0 = self.u(x0)
        self.x0 = x0

    def u(self, x: float) -> float:
        return math.log(x) if self.log else float(x)

    def x(self, u: float) -> float:
        """The value at ``u``, within the bounds (exp(log(b)) may pass b by a rounding)."""
        low, high = EFFECTS[self.name].bounds
        return min(max(math.exp(u) if self.log else u, low), high)

    def reaches(self) -> tuple[float, float]:
        """How far u may move down (negative) and up within the bounds."""
        return self.low - self.u0, self.high - self.u0

    def probe(self) -> float:
        """The probe's step in u: up, or down where up would pass the bound."""
        return self.fd_step if self.u0 + self.fd_step <= self.high else -self.fd_step


def _miss(lam: float, target: float) -> float:
    """How far a lambda is from the target, as |log| of their ratio (inf for 0 or inf)."""
    return abs(math.log(lam / target)) if 0 < lam < math.inf else math.inf


def _next_change(tried: list[tuple[float, float]], target: float, secant: list[PairedLine],
                 reach: float, settings: LimitsSettings) -> float | None:
    """The next change to replay after ``tried`` (xi, lambda replayed), all on one side: between the
    tightest bracket of the target, log-log interpolated, once there is one; else the ``secant`` line
    through the last replay, solved again (the change is not linear that far out)."""
    below = [p for p in tried if p[1] < target]
    above = [p for p in tried if p[1] >= target]
    if below and above:
        (x0, l0), (x1, l1) = max(below, key=lambda p: abs(p[0])), min(above, key=lambda p: abs(p[0]))
        if abs(x0) < abs(x1) and 0 < l0 < l1 < math.inf:
            w = math.log(target / l0) / math.log(l1 / l0)
            return math.copysign(math.exp((1 - w) * math.log(abs(x0)) + w * math.log(abs(x1))), x0)
    return smallest_change(secant, target, reach, settings)


def smallest_change(lines: list[PairedLine], target: float, reach: float,
                    settings: LimitsSettings = LimitsSettings()) -> float | None:
    """The smallest s in (0, ``reach``] (negative ``reach``: [reach, 0)) with lambda(s) >= ``target``, by a
    log grid and bisection; None when lambda stays below it."""
    sign, top = math.copysign(1.0, reach), abs(reach)
    xi_min = settings.xi_min
    if top <= xi_min:
        return None
    points = max(2, int(settings.grid_per_decade * math.log10(top / xi_min)))
    grid = np.logspace(math.log10(xi_min), math.log10(top), points)
    below = xi_min / 10
    for s in grid:
        if line_lambda(lines, sign * s) >= target:
            lo, hi = below, s
            for _ in range(settings.bisections):
                mid = math.sqrt(lo * hi)
                lo, hi = (lo, mid) if line_lambda(lines, sign * mid) >= target else (mid, hi)
            return sign * hi
        below = s
    return None


def reference(outcome: Outcome) -> Scored:
    """The model the changes are taken from: the verdict's cause, else the simulator as given."""
    return outcome.chosen if outcome.status == "explained" and outcome.chosen is not None else outcome.nominal


class Limits:
    """The detection limits of one finished diagnosis (module docstring); ``transitions``: what they replayed."""

    def __init__(self, ctx: Context, outcome: Outcome) -> None:
        self.ctx, self.cfg = ctx, ctx.cfg
        self.ref = reference(outcome)
        self.values = {n: v for n, v in (self.ref.fit.values if self.ref.fit else {}).items()
                       if n != "observation_noise"}
        self.domain = with_values(ctx.domain, self.values)
        named = set(outcome.chosen.effects) if outcome.status == "explained" and outcome.chosen else set()
        self.names = [n for n in ctx.names if n not in named and n != "observation_noise"]
        data, held = ctx.data, ctx.held
        self.groups, self.blocks = data.unit[held], data.block[held]
        self.before = (self.ref.resid**2).sum(axis=1)  # R's error: which rows are ordinary
        self.scored = outcome.scored
        self.transitions = 0

    def _predict(self, domains: list[DomainParameters]) -> list[np.ndarray]:
        start = self.ctx.replayer.control_steps
        out = self.ctx.replayer.predict_many(domains, self.ctx.held) if domains else []
        self.transitions += self.ctx.replayer.control_steps - start
        return out

    def _lines(self, pred: np.ndarray, per: float = 1.0, base: np.ndarray | None = None) -> list[PairedLine]:
        """The paired lines of R against a truth that predicts ``pred``: R's change of the predictions
        from that truth's (or that of ``base``'s predictions), divided by ``per`` (per unit of u of the
        change that made ``pred``)."""
        change = ((self.ref.pred if base is None else base) - pred) / self.ctx.data.scale / per
        return paired_lines(change, self.ref.resid, self.before, self.groups, self.blocks, self.cfg.tail_cut)

    def _with(self, name: str, x: float) -> DomainParameters:
        return with_values(self.domain, {name: x})

    def compute(self) -> dict[str, DetectionLimit]:
        target = self.cfg.detection_lambda
        continuous = [_Line(n, EFFECTS[n].value_in(self.domain), self.cfg.fit.fd_step) for n in self.names
                      if n != "action_delay"]
        first = self._first_changes(continuous, target)
        tried = self._replayed(continuous, {i: xi for i, (_, xi) in first.items()}, target)
        out: dict[str, DetectionLimit] = {}
        for i, c in enumerate(continuous):
            changes: list[float | None] = [None, None]
            lams: list[float | None] = [None, None]
            replayed = [False, False]
            if i in first:
                side = first[i][0]
                xi, lam, pred = min(tried[i], key=lambda p: _miss(p[1], target))  # nearest lambda = target
                changes[side], lams[side], replayed[side] = float(c.x(c.u0 + xi) - c.x0), float(lam), True
                # the other way on the secant through that replay (the probe's is rougher that far out)
                secant = self._lines(pred, xi)
                other = smallest_change(secant, target, c.reaches()[1 - side], self.cfg.limits)
                if other is not None:
                    changes[1 - side] = float(c.x(c.u0 + other) - c.x0)
                    lams[1 - side] = float(line_lambda(secant, other))
            out[c.name] = self._limit(c.name, c.x0, changes, lams, replayed)
        if "action_delay" in self.names:
            out["action_delay"] = self._delay(target)
        return {n: out[n] for n in EFFECTS if n in out}

    def _free_probe(self, c: _Line) -> list[PairedLine] | None:
        """The paired lines of the search's own fit of effect ``c`` alone, scored on the held-out rows: the
        secant from the simulator as given to that fit, when it moved the value by ``limits.free_probe`` in u
        (a replay saved; around the simulator's values, not the verdict's: the check replay is around R's)."""
        single, nominal = self.scored.get((c.name,)), self.scored.get(())
        if single is None or nominal is None or single.fit is None or single.fit.at_bound:
            return None
        du = c.u(single.fit.values[c.name]) - c.u0
        low, high = self.cfg.limits.free_probe
        if not low <= abs(du) <= high:
            return None
        return self._lines(single.pred, du, nominal.pred)

    def _first_changes(self, continuous: list[_Line], target: float) -> dict[int, tuple[int, float]]:
        """effect -> (side, change in u) that the linearization from a probe (:meth:`_free_probe`, else one
        replay) solves: up (side 1), or down (side 0) where no change up to the bound shows."""
        free = [self._free_probe(c) for c in continuous]
        replays = iter(self._predict([self._with(c.name, c.x(c.u0 + c.probe()))
                                      for c, lines in zip(continuous, free) if lines is None]))
        first = {}
        for i, c in enumerate(continuous):
            lines = free[i] or self._lines(next(replays), c.probe())
            for side in (1, 0):
                xi = smallest_change(lines, target, c.reaches()[side], self.cfg.limits)
                if xi is not None:
                    first[i] = (side, xi)
                    break
        return first

    def _replayed(self, continuous: list[_Line], pending: dict[int, float], target: float
                  ) -> dict[int, list[tuple[float, float, np.ndarray]]]:
        """Each effect's changes replayed, (xi, lambda, predictions), from ``pending`` on: refined while
        lambda misses the target by more than ``limits.lambda_tolerance``, at most ``limits.refine_rounds``
        times."""
        tried: dict[int, list[tuple[float, float, np.ndarray]]] = {i: [] for i in pending}
        settings = self.cfg.limits
        for round_ in range(1 + settings.refine_rounds):
            todo = list(pending.items())
            preds = self._predict([self._with(continuous[i].name, continuous[i].x(continuous[i].u0 + xi))
                                   for i, xi in todo])
            pending = {}
            for (i, xi), pred in zip(todo, preds):
                lam = line_lambda(self._lines(pred))
                tried[i].append((xi, lam, pred))
                if _miss(lam, target) > math.log(settings.lambda_tolerance) and round_ < settings.refine_rounds:
                    reach = continuous[i].reaches()[1 if xi > 0 else 0]
                    again = _next_change([(x, lm) for x, lm, _ in tried[i]], target, self._lines(pred, xi), reach,
                                         settings)
                    if again is not None and all(again != x for x, _, _ in tried[i]):
                        pending[i] = again
        return tried

    def _delay(self, target: float) -> DetectionLimit:
        """Whole steps from R's delay, each way, until lambda reaches ``target`` (or the bound)."""
        d0 = int(EFFECTS["action_delay"].value_in(self.domain))
        low, high = (int(b) for b in EFFECTS["action_delay"].bounds)
        changes: list[float | None] = [None, None]
        lams: list[float | None] = [None, None]
        for side, (step, end) in enumerate(((-1, low), (1, high))):
            for k in list(range(d0 + step, end + step, step))[:self.cfg.limits.delay_steps_max]:
                (pred,) = self._predict([self._with("action_delay", k)])
                lam = line_lambda(self._lines(pred))
                if lam >= target:
                    changes[side], lams[side] = float(k - d0), float(lam)
                    break
        return self._limit("action_delay", float(d0), changes, lams, [c is not None for c in changes])

    @staticmethod
    def _limit(name: str, x0: float, changes: list[float | None], lams: list[float | None],
               replayed: list[bool]) -> DetectionLimit:
        return DetectionLimit(name, EFFECTS[name].unit, float(x0), changes, lams, replayed)


def detection_limits(ctx: Context, outcome: Outcome) -> tuple[dict[str, DetectionLimit], int]:
    """The report's ``detection_limits`` (module docstring) and the transitions they replayed."""
    limits = Limits(ctx, outcome)
    return limits.compute(), limits.transitions
