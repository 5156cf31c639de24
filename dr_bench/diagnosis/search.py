"""The search over the candidate library: every effect (and group) alone, then forward selection of
an effect set of any size, then the verdict (steps 3 to 7 of the method in :mod:`dr_bench.diagnosis.core`).

Effects are fitted on a subsample of the fitting rows (:mod:`.fit`) and scored on the held-out rows
(:mod:`.scoring`). Forward selection starts from the best single candidate and adds, one at a time,
the effect (or group) that most improves the held-out fit, refitting the whole set jointly; it stops
when the best addition is not significant: it must remove a share of what the set leaves, by more than
``z`` standard errors of a paired comparison on the same held-out rows (where sensor noise cancels),
with every effect moved from the simulator's value (a group's members the data leave where they were
drop out of its addition). Backward elimination then drops what later additions made redundant, but
never a member the set needs to pass the floor or the multi-step test. The noise floor (:mod:`.noise`)
is estimated from the best single model and again from each set selection accepts. The verdict tries
the best few candidates, each refitted on the multi-step error, against the multi-step test
(:mod:`.multistep`); when the best fails it, selection goes on on the multi-step error
(:meth:`.multistep.HorizonCheck.grow`). A cause whose fitted values amount, up to a common scaling, to
an effect excluded from the library is a stand-in (:mod:`.scaling`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import Fit, Fitter, confidence_intervals, moved, with_values
from dr_bench.diagnosis.multistep import OBSERVATION_NOISE, HorizonCheck
from dr_bench.diagnosis.noise import estimate_floor, observation_noise
from dr_bench.diagnosis.outcome import Outcome, SearchStep, effect_key
from dr_bench.diagnosis.scaling import SCALE_INVARIANT, scale_equivalent, scaled_stand_in, smaller_readings
from dr_bench.diagnosis.scoring import Judge, Scored, rank
from dr_bench.domain.effects import EFFECT_GROUPS, EFFECTS
from dr_bench.domain.parameters import DomainParameters


class Search:
    """Fits and scores the candidate library of one diagnosis (see the module's docstring)."""

    def __init__(self, ctx: Context) -> None:
        self.ctx, self.cfg = ctx, ctx.cfg
        self.rng = np.random.default_rng(ctx.seed)
        self.obs_noise, self.obs_noise_how = 0.0, ""
        self.judge: Judge | None = None
        self.sets_fitted = 0
        self.selected: tuple[str, ...] | None = None  # the set forward selection ends with
        self.horizon = HorizonCheck(ctx, lambda: self.judge.floor.sensor)

    def run(self) -> Outcome:
        ctx, cfg = self.ctx, self.cfg
        n_fit = cfg.fit_rows if ctx.replayer.batched else cfg.fit_rows_unbatched
        fit_sub = np.sort(self.rng.choice(ctx.fit_rows, min(n_fit, len(ctx.fit_rows)), replace=False))
        fitter = Fitter(ctx.replayer, ctx.data, ctx.domain, fit_sub)
        set_sub = np.sort(self.rng.choice(fit_sub, max(1, int(cfg.set_rows_fraction * len(fit_sub))), replace=False))
        set_fitter = Fitter(ctx.replayer, ctx.data, ctx.domain, set_sub)
        physical = [n for n in ctx.names if n != "observation_noise"]
        scored = self._singles(fitter, physical)
        selection: list[SearchStep] = []
        if self.judge.detected and len(scored) > 1:
            selection = self._forward_selection(scored, physical, set_fitter)
        outcome = self._verdict(scored, len(fit_sub), selection)
        model = outcome.after_model
        if outcome.status != "no_gap" and model is not None and model.fit is not None:
            outcome.intervals = confidence_intervals(fitter, model.fit.values, ctx.data.episode[fit_sub])
        return outcome

    # ---------------------------------------------------------------------------------- models
    def _domain(self, fit: Fit | None) -> DomainParameters:
        return self.ctx.domain if fit is None else with_values(self.ctx.domain, fit.values)

    def _modelled_noise(self) -> float:
        """The observation noise a candidate adds to the predicted residual: none in an
        observation-only file, where the estimate comes from the noise floor (it is in the floor)."""
        return self.obs_noise if self.ctx.data.has_state else 0.0

    def _score_model(self, fit: Fit | None) -> Scored:
        ctx = self.ctx
        pred = ctx.replayer.predict(self._domain(fit), ctx.held)
        resid = (pred - ctx.data.target[ctx.held]) / ctx.data.scale
        noise = self._modelled_noise() if (fit is not None and "observation_noise" in fit.values) else 0.0
        return Scored(fit, resid, pred, noise)

    def _with_noise(self, physical: Scored | None, nominal: Scored) -> Scored:
        """``physical`` (None: the nominal simulator) with observation noise modelled: the estimate,
        not a fit (noise does not change a replay, only the residual it leaves)."""
        values = dict(physical.fit.values) if physical is not None else {}
        values["observation_noise"] = self.obs_noise
        key = effect_key(list(values))
        base = physical or nominal
        fit = Fit(key, {k: values[k] for k in key}, base.fit.fit_loss if base.fit else float("nan"), 0,
                  list(base.fit.at_bound) if base.fit else [])
        return Scored(fit, base.resid, base.pred, self._modelled_noise())

    def _floor(self, model: Scored) -> None:
        """Estimate the noise floor from ``model``'s held-out residual (the best model so far)."""
        floor = estimate_floor(self.ctx, model.effects, self._domain(model.fit), model.resid, model.pred)
        if self.judge is None:
            self.judge = Judge(self.ctx, floor)
        else:
            self.judge.floor = floor
        self.obs_noise, self.obs_noise_how = observation_noise(self.ctx.data, floor.sensor)

    @staticmethod
    def _best(scored: dict[tuple[str, ...], Scored]) -> Scored:
        return min(scored.values(), key=lambda m: float(np.sum(m.resid**2)))

    def _groups(self, physical: list[str]) -> dict[str, tuple[str, ...]]:
        """The groups whose members are all in the library."""
        return {name: members for name, members in EFFECT_GROUPS.items() if all(m in physical for m in members)}

    # --------------------------------------------------------------------------------- singles
    def _singles(self, fitter: Fitter, physical: list[str]) -> dict[tuple[str, ...], Scored]:
        """Every physical effect fitted alone and every group fitted jointly, scored; the floor from
        the best; observation noise (estimated, not fitted) as a candidate of its own."""
        fits = {(name,): fitter.fit_single(name) for name in physical}
        for members in self._groups(physical).values():
            fit = fitter.fit_set(None, members)
            # a group is a candidate only when every member moves: otherwise it is a smaller set, which
            # the singles and forward selection already reach
            if all(moved(n, fit.values[n], self.ctx.domain) for n in members):
                fits[effect_key(members)] = fit
        nominal = self._score_model(None)
        scored: dict[tuple[str, ...], Scored] = {(): nominal}
        for key, fit in fits.items():
            scored[key] = self._score_model(fit)
        self._floor(self._best(scored))
        if "observation_noise" in self.ctx.names:
            scored[OBSERVATION_NOISE] = self._with_noise(None, nominal)
        self.judge.score_all(scored)
        return scored

    # ------------------------------------------------------------------------ forward selection
    def _forward_selection(self, scored: dict[tuple[str, ...], Scored], physical: list[str],
                           set_fitter: Fitter) -> list[SearchStep]:
        """Grow the set from the best single candidate, one significant addition at a time (see the
        module's docstring); every step is recorded, the last (not kept) one too. Sets that selection
        did not keep leave ``scored``."""
        current = rank([m for k, m in scored.items() if k])[0]
        steps: list[SearchStep] = []
        kept = {current.effects}
        while True:
            tried = self._additions(scored, current, physical, set_fitter)
            if not tried:
                break
            self.judge.score_all(scored)
            best = min(tried, key=lambda m: m.stats.total)  # modelled observation noise counts here
            step = self._step(current, best, tried, scored)
            steps.append(step)
            if not step.accepted:
                break
            current = best
            kept.add(best.effects)
            if not best.obs_noise:
                self._floor(best)
            self.judge.score_all(scored)
        current, removed = self._eliminate(scored, current, set_fitter, steps)
        self.selected = current.effects
        kept = {k for k in kept | {current.effects} if not set(k) & removed}
        for key in [k for k in scored if len(k) >= 2 and k not in kept
                    and (k not in self._group_keys(physical) or set(k) & removed)]:
            del scored[key]
        self.judge.score_all(scored)
        for step in steps:  # the explained shares as the final floor gives them
            if step.effects in scored:
                step.explained = float(scored[step.effects].stats.explained)
        return steps

    def _eliminate(self, scored: dict[tuple[str, ...], Scored], current: Scored, set_fitter: Fitter,
                   steps: list[SearchStep]) -> tuple[Scored, set[str]]:
        """Backward elimination: drop, one at a time, the effect whose removal (the rest refitted) costs
        the held-out fit least, while that cost is not significant (a group's member that did not move
        for the data, an early effect that later ones made redundant). Returns the set and what left it."""
        nominal, removed = scored[()], set()
        while len(current.effects) >= 2:
            without = []
            for name in current.effects:
                key = effect_key([n for n in current.effects if n != name])
                if key not in scored:
                    physical_key = tuple(n for n in key if n != "observation_noise")
                    fit = set_fitter.refit(physical_key, current.fit.values)
                    self.sets_fitted += 1
                    model = self._score_model(fit)
                    scored[key] = self._with_noise(model, nominal) if "observation_noise" in key else model
                without.append((name, scored[key]))
            self.judge.score_all(scored)
            costs = [(name, m, *self._cost(m, current, scored, share=False)) for name, m in without]
            # A set that accounts for the gap down to the floor keeps every member it cannot lose without
            # failing that test: with few held-out episodes the paired SE alone can call a real share
            # (7 % of the gap, a foot mass seen mostly in stance) not significant.
            if self.judge.passes(current, nominal)[0]:
                costs = [c for c in costs if self.judge.passes(c[1], nominal)[0]]
                # ... and the multi-step test, which sees what the one-step SE can hide
                if costs and self.horizon.ok(self.horizon.polish(current, scored, self._rescore)):
                    costs = [c for c in costs if self.horizon.ok(self.horizon.polish(c[1], scored, self._rescore)) is not False]
            if not costs:
                break
            name, model, gain, se, needed = min(costs, key=lambda c: c[2] - c[4])
            if gain > needed:
                break
            steps.append(SearchStep(model.effects, (), dict(model.fit.values) if model.fit else {},
                                       float(model.stats.explained), float(gain), float(se), float(needed), True,
                                       "removed: keeping it is not significant", [m.effects for _, m in without],
                                       (name,)))
            current, removed = model, removed | {name}
        return current, removed

    def _cost(self, smaller: Scored, larger: Scored, scored: dict[tuple[str, ...], Scored],
              share: bool = True) -> tuple[float, float, float]:
        """What ``larger`` gains on ``smaller`` (paired, held out), its SE, and the gain needed: significant,
        and with ``share`` (an addition) also ``set_reduction`` of what ``smaller`` leaves."""
        cfg, judge = self.cfg, self.judge
        gain, se = judge.paired(smaller, larger)
        if larger.obs_noise and not smaller.obs_noise:  # modelled noise: no paired evidence
            gain, se = smaller.stats.total - larger.stats.total, larger.stats.se_total
        needed = max(cfg.z * se, cfg.detect_min * judge.floor.total, 1e-4 * max(scored[()].stats.total, 0.0),
                     cfg.set_reduction * max(smaller.stats.total, 0.0) if share else 0.0)
        return float(gain), float(se), float(needed)

    def _group_keys(self, physical: list[str]) -> set[tuple[str, ...]]:
        return {effect_key(m) for m in self._groups(physical).values()}

    def _additions(self, scored: dict[tuple[str, ...], Scored], current: Scored, physical: list[str],
                   set_fitter: Fitter) -> list[Scored]:
        """Fit the additions worth trying to ``current``: the effects a linearized step screens best
        (an effect can hide behind a large first one and rank low on its own), the best few single
        candidates while the set fails, every group, and observation noise."""
        cfg, judge, nominal = self.cfg, self.judge, scored[()]
        has_noise = "observation_noise" in current.effects
        base = None if current.effects == OBSERVATION_NOISE else current
        in_set = set(current.effects)
        singles = [scored[(n,)] for n in physical if n not in in_set and (n,) in scored]
        names: list[tuple[str, ...]] = []
        if base is None:  # the noise hides the physics: the effects that improve most on their own
            singles.sort(key=lambda m: -judge.paired(nominal, m)[0])
            names += [m.effects for m in singles[: cfg.partners]]
        else:
            gains = set_fitter.screen_partners(base.fit, [m.fit for m in singles])
            names += [m.effects for g, m in sorted(zip(gains, singles), key=lambda g: -g[0])[: cfg.partners] if g > 0]
            if not judge.passes(current, nominal)[0]:
                names += [m.effects for m in rank(singles)[: cfg.set_top] if m.stats.explained > 0]
        names += [members for members in self._groups(physical).values()
                  if effect_key(members) in scored and not set(members) <= in_set]
        tried: list[Scored] = []
        for added in dict.fromkeys(names):
            key = effect_key(current.effects + added)
            if key not in scored:
                if base is None:
                    physical_model = scored[effect_key(added)]
                else:
                    fit = set_fitter.fit_set(base.fit, added)
                    self.sets_fitted += 1
                    # A group's members the data leave at the simulator's value: the others are the
                    # addition (a thigh and a foot mass, not all four link masses), refitted until all move.
                    still = [n for n in added if not moved(n, fit.values[n], self.ctx.domain)]
                    while fit is not None and still and len(still) < len(added):
                        added = tuple(n for n in added if n not in still)
                        key = effect_key(current.effects + added)
                        fit = set_fitter.fit_set(base.fit, added) if key not in scored else None
                        self.sets_fitted += fit is not None
                        still = [n for n in added if fit is not None and not moved(n, fit.values[n], self.ctx.domain)]
                    physical_model = self._score_model(fit) if fit is not None else None
                if physical_model is not None:
                    scored[key] = self._with_noise(physical_model, nominal) if has_noise else physical_model
            tried.append(scored[key])
        if not has_noise and self.obs_noise > 0 and self.ctx.data.has_state and "observation_noise" in self.ctx.names:
            key = effect_key(current.effects + OBSERVATION_NOISE)
            scored.setdefault(key, self._with_noise(current, nominal))
            tried.append(scored[key])
        return [m for m in tried if m.effects != current.effects]

    def _step(self, current: Scored, best: Scored, tried: list[Scored],
              scored: dict[tuple[str, ...], Scored]) -> SearchStep:
        """Whether ``best`` is a significant improvement on ``current`` (see the module's docstring)."""
        cfg = self.cfg
        gain, se, needed = self._cost(current, best, scored)
        added = tuple(n for n in best.effects if n not in current.effects)
        unmoved = [n for n in added if not moved(n, best.fit.values[n], self.ctx.domain)]
        if unmoved:
            accepted, reason = False, f"{', '.join(unmoved)} not moved from the simulator's value"
        elif gain <= needed:
            accepted, reason = False, "not significant" if gain <= cfg.z * se else "too small a share of what the set leaves"
        else:
            accepted, reason = True, "significant"
        return SearchStep(best.effects, added, dict(best.fit.values), float(best.stats.explained), float(gain),
                             float(se), float(needed), accepted, reason, [m.effects for m in tried])

    # --------------------------------------------------------------------------------- verdict
    def _rescore(self, fit: Fit, scored: dict[tuple[str, ...], Scored]) -> Scored:
        """``fit`` scored (observation noise, if in the set, modelled again) in its set's place in ``scored``."""
        scored[fit.effects] = model = self._score_model(fit)
        self.judge.score_all(scored)
        return model

    def _scaling_alike(self, model: Scored, scored: dict[tuple[str, ...], Scored]) -> tuple[str, float] | None:
        """:func:`scale_equivalent` of ``model``'s values; or, when a weakly seen member scatters beyond its
        tolerance, the same answer if ``model`` predicts the held-out rows no better (paired) than the common
        scaling of its members at their median factor (one replay)."""
        values, base = model.fit.values, self.ctx.domain
        equivalent = scale_equivalent(values, base)
        loose = scale_equivalent(values, base, centre="median", tolerance=np.inf) if equivalent is None else None
        if loose is None:
            return equivalent
        k = float(np.log(EFFECTS[loose[0]].value_in(base) / loose[1]))
        common = {**values, **{n: EFFECTS[n].value_in(base) * np.exp(k) for n in SCALE_INVARIANT
                                  if n in values and EFFECTS[n].value_in(base) > 0}}
        scaled = self._score_model(Fit(model.effects, common, float("nan")))
        gain, se = self.judge.paired(scaled, model)
        return None if gain > self.cfg.z * se else loose

    def _grow(self, model: Scored, scored: dict[tuple[str, ...], Scored], selection: list[SearchStep],
              is_cause: Callable[[Scored], bool], past_pass: bool = False) -> Scored | None:
        """``model``, which fails the multi-step test (or passes it, with ``past_pass``), grown by selection
        on the multi-step error (:meth:`.multistep.HorizonCheck.grow`); the grown set when ``is_cause``
        accepts it. Its steps join ``selection``."""
        nominal, noise = scored[()], "observation_noise" in model.effects
        fitted = 0  # every set the selection fits, kept or not (the report's sets_fitted)

        def score(fit: Fit) -> Scored:
            nonlocal fitted
            fitted += 1
            if not noise:
                return self._rescore(fit, scored)
            physical = scored[fit.effects] = self._score_model(fit)  # scored once, with its noisy twin
            grown = scored[effect_key([*fit.effects, *OBSERVATION_NOISE])] = self._with_noise(physical, nominal)
            self.judge.score_all(scored)
            return grown

        singles = {k: m for k, m in scored.items() if len(k) == 1 and k != OBSERVATION_NOISE}
        before = dict(scored)
        grown, steps = self.horizon.grow(model, singles, score, past_pass)
        self.sets_fitted += fitted
        if past_pass:  # the sets tried and not kept leave the candidates as they were
            kept = {step.model.effects for step in steps}
            kept |= {tuple(n for n in key if n not in OBSERVATION_NOISE) for key in kept}  # a noisy twin's set
            for key in [k for k in scored if k not in kept and scored[k] is not before.get(k)]:
                if key in before:
                    scored[key] = before[key]
                else:
                    del scored[key]
            self.judge.score_all(scored)
        cause = bool(steps) and is_cause(grown)
        reason = "significant on the multi-step error" + ("" if cause else ", but the grown set fails the verdict's tests")
        for step in steps:
            values = dict(step.model.fit.values) if step.model.fit else {}
            selection.append(SearchStep(step.model.effects, step.added, values, float(step.model.stats.explained),
                                        step.gain, step.se, self.cfg.z * step.se, cause, reason, step.tried))
        return grown if cause else None

    def _selected_first(self, models: list[Scored]) -> list[Scored]:
        """``models`` with forward selection's set first. Each of its additions was significant, paired,
        which the ranking cannot show once two nested sets both reach the floor (explained is then 100 %
        for both and the smaller ranks first: suite case 190 named a delay and the noise without the
        damping selection had added at 9 SE)."""
        return sorted(models, key=lambda m: m.effects != self.selected)

    def _improves(self, nominal: Scored, model: Scored) -> bool:
        gain, se = self.judge.paired(nominal, model)
        return gain > self.cfg.z * se

    def _verdict(self, scored: dict[tuple[str, ...], Scored], fit_subsample: int,
                 selection: list[SearchStep]) -> Outcome:
        cfg, judge = self.cfg, self.judge
        nominal = scored[()]
        candidates = rank([m for k, m in scored.items() if k])
        status, chosen = "unexplained", None
        if not judge.detected:
            # The one-step test sees no gap. The multi-step test may: an effect refitted on the
            # multi-step error that predicts the horizon significantly better (paired, so it does not
            # lean on the estimated floor) shows one (set after the refits, which re-score). A cause is
            # named only on strong evidence (``multistep_name_z``): with the one-step test blind, a
            # withheld effect's stand-in passes the horizon as well as a cause does.
            screened = self.horizon.screen(scored, self._rescore)
            if self.horizon.any_gain(screened):
                judge.detected, judge.detected_by = True, "the multi-step test (the one-step gap is within the floor's uncertainty)"
                chosen = self.horizon.first_cause(screened, cfg.multistep_name_z)
            else:
                status = "no_gap"
        elif judge.regime == "paired":
            # The one-step gap is within the floor's uncertainty, but a candidate improves the held-out
            # predictions significantly. The multi-step test has the power the one-step floor lacks: a
            # cause predicts the horizon better than the simulator as given and leaves nothing there
            # that noise does not.
            improving = self._selected_first(
                [m for m in candidates if not (m.fit and m.fit.at_bound) and self._improves(nominal, m)])
            tried = [self.horizon.polish(m, scored, self._rescore) for m in improving[: cfg.multistep_candidates]]
            chosen = self.horizon.first_cause(tried) or self.horizon.first_cause(self.horizon.screen(scored, self._rescore))
            if chosen is None and tried:
                chosen = self._grow(tried[0], scored, selection, lambda m: self.horizon.first_cause([m]) is not None)
        else:
            passing = self._selected_first([m for m in candidates if judge.passes(m, nominal)[0]])
            # a cause also passes the multi-step test (a test that cannot run does not veto)
            tried = [self.horizon.polish(m, scored, self._rescore) for m in passing[: cfg.multistep_candidates]]

            def is_cause(m: Scored) -> bool:
                return bool(self.horizon.ok(m)) and judge.passes(m, nominal)[0]

            chosen = next((m for m in tried if self.horizon.ok(m) is not False), None)
            if chosen is None and tried:
                chosen = self._grow(tried[0], scored, selection, is_cause)
            if chosen is not None:  # a set that reaches the floor may still lack an effect the horizon shows
                chosen = self._grow(chosen, scored, selection, is_cause, past_pass=True) or chosen
        candidates = rank([m for k, m in scored.items() if k])
        status = "explained" if chosen is not None else status
        if status != "no_gap":
            self.horizon.ok(None)
        equivalent, larger = None, None
        if chosen is not None:
            chosen = scored[chosen.effects]
            alike = self._scaling_alike(chosen, scored)
            equivalent = {alike[0]: alike[1]} if alike else scaled_stand_in(chosen.fit.values, self.ctx.domain)
            excluded = equivalent is not None and not set(equivalent) <= set(self.ctx.names)
            simpler = None if excluded else self._simpler_reading(chosen, equivalent, scored)
            larger, first = (chosen.effects, simpler) if simpler is not None else (None, chosen)
            candidates = [first] + [m for m in candidates if m.effects != first.effects]  # the cause first
            # a common scaling that stands in for an excluded effect: not a cause the data can name
            status, chosen, equivalent = ("unexplained", None, equivalent) if excluded else (status, first, None)
        stand_in = None if (status != "unexplained" or not candidates) else candidates[0]
        if stand_in is not None:
            self.horizon.ok(stand_in)
        return Outcome(scored, candidates, status, chosen, stand_in, judge, fit_subsample, self.sets_fitted,
                       selection, self.obs_noise, self.obs_noise_how, equivalent, multistep=self.horizon.tests,
                       larger_reading=larger)

    def _simpler_reading(self, model: Scored, exact: dict[str, float] | None,
                         scored: dict[tuple[str, ...], Scored]) -> Scored | None:
        """The smallest of :func:`.scaling.smaller_readings` (of one size, the best held out first; at most
        ``multistep_candidates`` refitted on the multi-step error) that passes the tests ``model`` passed and
        predicts no worse (paired), in ``scored``. Suite cases 105 and 138 named five effects for two and four."""
        nominal, judge, base, chosen, cap = scored[()], self.judge, self.ctx.domain, None, self.cfg.multistep_candidates
        detection = judge.detected, judge.detected_by  # settled before the verdict: re-scoring must not reset it
        readings = {effect_key(list(v)): v for v in smaller_readings(model.fit.values, exact, base, self.ctx.names)}
        new = [key for key in readings if key not in scored]
        for key in new:
            scored[key] = self._score_model(Fit(key, {n: readings[key][n] for n in key}, float("nan")))
        judge.score_all(scored)  # once for all of them (each _rescore would score every model again)
        order = sorted(readings, key=lambda k: (len(k), scored[k].stats.total))
        exact_key = effect_key([*(n for n in model.fit.values if n not in SCALE_INVARIANT), *exact]) if exact else None
        for key in order[:cap] + [k for k in order[cap:] if k == exact_key]:  # the same dynamics: always tried
            simpler = self.horizon.polish(scored[key], scored, self._rescore)
            worse, se = judge.paired(simpler, model)
            if not (worse > self.cfg.z * se or (judge.passes(model, nominal)[0] and not judge.passes(simpler, nominal)[0])
                    or (self.horizon.ok(model) and not self.horizon.ok(simpler))):
                chosen = simpler
                break
        for key in [k for k in new if chosen is None or k != chosen.effects]:
            del scored[key]
            self.horizon.tests.pop(key, None)
        judge.score_all(scored)
        judge.detected, judge.detected_by = detection
        return chosen
