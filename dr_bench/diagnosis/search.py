"""The search over the candidate library: every effect (and group) alone, then forward selection of
an effect set of any size (:mod:`.selection`), then the verdict (steps 3 to 7 of the method in
:mod:`dr_bench.diagnosis.core`).

The verdict tries the best few candidates, each refitted on the multi-step error, against the
multi-step test (:mod:`.multistep`); when the best fails it, selection goes on on the multi-step error
(:meth:`.multistep.HorizonCheck.grow`). A cause whose fitted values amount, up to a common scaling, to
an effect excluded from the library is a stand-in (:mod:`.scaling`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dr_bench.diagnosis.fit import Fit, Fitter, confidence_intervals, moved
from dr_bench.diagnosis.multistep import MULTISTEP_DETECTION, OBSERVATION_NOISE
from dr_bench.diagnosis.outcome import Outcome, SearchStep, effect_key
from dr_bench.diagnosis.scaling import SCALE_INVARIANT, scale_equivalent, scaled_stand_in, smaller_readings
from dr_bench.diagnosis.scoring import Scored, rank
from dr_bench.diagnosis.selection import ForwardSelection
from dr_bench.domain.effects import EFFECTS


class Search(ForwardSelection):
    """Fits and scores the candidate library of one diagnosis (see the module's docstring)."""

    def run(self) -> Outcome:
        ctx, cfg = self.ctx, self.cfg
        n_fit = cfg.fit_rows if ctx.replayer.batched else cfg.fit_rows_unbatched
        fit_sub = np.sort(self.rng.choice(ctx.fit_rows, min(n_fit, len(ctx.fit_rows)), replace=False))
        fitter = Fitter(ctx.replayer, ctx.data, ctx.domain, fit_sub, cfg.fit)
        set_sub = np.sort(self.rng.choice(fit_sub, max(1, int(cfg.set_rows_fraction * len(fit_sub))), replace=False))
        set_fitter = Fitter(ctx.replayer, ctx.data, ctx.domain, set_sub, cfg.fit)
        physical = [n for n in ctx.names if n != "observation_noise"]
        scored = self._singles(fitter, physical)
        selection: list[SearchStep] = []
        if self.judge.detected and len(scored) > 1:
            selection = self._forward_selection(scored, physical, set_fitter)
        outcome = self._verdict(scored, len(fit_sub), selection)
        model = outcome.after_model
        if outcome.status != "no_gap" and model is not None and model.fit is not None:
            outcome.intervals = confidence_intervals(fitter, model.fit.values, ctx.data.unit[fit_sub])
        return outcome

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

    # --------------------------------------------------------------------------------- verdict
    def _scaling_alike(self, model: Scored, scored: dict[tuple[str, ...], Scored]) -> tuple[str, float] | None:
        """:func:`scale_equivalent` of ``model``'s values; or, when a weakly seen member scatters beyond its
        tolerance, the same answer if ``model`` predicts the held-out rows no better (paired) than the common
        scaling of its members at their median factor (one replay)."""
        values, base = model.fit.values, self.ctx.domain
        equivalent = scale_equivalent(values, base, tolerance=self.cfg.scaling.tolerance)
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
        for both, and the smaller, which lacks a significant addition, would rank first)."""
        return sorted(models, key=lambda m: m.effects != self.selected)

    def _improves(self, nominal: Scored, model: Scored) -> bool:
        gain, se = self.judge.paired(nominal, model)
        return gain > self.cfg.z * se

    def _verdict(self, scored: dict[tuple[str, ...], Scored], fit_subsample: int,
                 selection: list[SearchStep]) -> Outcome:
        """Step 7: the cause the tests accept in the regime the gap's detection left (no gap seen one step
        ahead, a gap within the floor's uncertainty, or one above it), then how the report reads it."""
        status, chosen = "unexplained", None
        if not self.judge.detected:
            status, chosen = self._cause_seen_multistep(scored)
        elif self.judge.regime == "paired":
            chosen = self._cause_paired(scored, selection)
        else:
            chosen = self._cause_at_floor(scored, selection)
        return self._outcome(scored, chosen, status, fit_subsample, selection)

    def _cause_seen_multistep(self, scored: dict[tuple[str, ...], Scored]) -> tuple[str, Scored | None]:
        """The one-step test sees no gap. The multi-step test may: an effect refitted on the multi-step error
        that predicts the horizon significantly better (paired, so it does not lean on the estimated floor)
        shows one (set after the refits, which re-score). A cause is named only on strong evidence
        (``multistep_name_z``): with the one-step test blind, a withheld effect's stand-in passes the horizon
        as well as a cause does. (status, cause): ``no_gap`` when neither test shows one."""
        screened = self.horizon.screen(scored, self._rescore)
        if not self.horizon.any_gain(screened):
            return "no_gap", None
        self.judge.detected, self.judge.detected_by = True, MULTISTEP_DETECTION
        return "unexplained", self.horizon.first_cause(screened, self.cfg.multistep_name_z)

    def _cause_paired(self, scored: dict[tuple[str, ...], Scored], selection: list[SearchStep]) -> Scored | None:
        """The one-step gap is within the floor's uncertainty, but a candidate improves the held-out predictions
        significantly. The multi-step test has the power the one-step floor lacks: a cause predicts the horizon
        better than the simulator as given and leaves nothing there that noise does not."""
        nominal, candidates = scored[()], rank([m for k, m in scored.items() if k])
        improving = self._selected_first(
            [m for m in candidates if not (m.fit and m.fit.at_bound) and self._improves(nominal, m)])
        tried = [self.horizon.polish(m, scored, self._rescore) for m in improving[: self.cfg.multistep_candidates]]
        chosen = self.horizon.first_cause(tried) or self.horizon.first_cause(self.horizon.screen(scored, self._rescore))
        if chosen is None and tried:
            chosen = self._grow(tried[0], scored, selection, lambda m: self.horizon.first_cause([m]) is not None)
        return chosen

    def _cause_at_floor(self, scored: dict[tuple[str, ...], Scored], selection: list[SearchStep]) -> Scored | None:
        """The gap lies above the floor's uncertainty: a cause reaches the floor and also passes the multi-step
        test (a test that cannot run does not veto); the best that fails it may grow on the multi-step error,
        and one that passes may still gain an effect the horizon shows."""
        judge, nominal = self.judge, scored[()]
        passing = self._selected_first([m for m in rank([m for k, m in scored.items() if k])
                                        if judge.passes(m, nominal)[0]])
        tried = [self.horizon.polish(m, scored, self._rescore) for m in passing[: self.cfg.multistep_candidates]]

        def is_cause(m: Scored) -> bool:
            return bool(self.horizon.ok(m)) and judge.passes(m, nominal)[0]

        chosen = next((m for m in tried if self.horizon.ok(m) is not False), None)
        if chosen is None and tried:
            chosen = self._grow(tried[0], scored, selection, is_cause)
        if chosen is not None:  # a set that reaches the floor may still lack an effect the horizon shows
            chosen = self._grow(chosen, scored, selection, is_cause, past_pass=True) or chosen
        return chosen

    def _outcome(self, scored: dict[tuple[str, ...], Scored], chosen: Scored | None, status: str,
                 fit_subsample: int, selection: list[SearchStep]) -> Outcome:
        """The search's outcome: the candidates ranked (the cause first), the cause as the report reads it, and
        the best candidate as the stand-in where none is named."""
        candidates = rank([m for k, m in scored.items() if k])
        status = "explained" if chosen is not None else status
        if status != "no_gap":
            self.horizon.ok(None)
        equivalent, larger = None, None
        if chosen is not None:
            status, chosen, candidates, equivalent, larger = self._read_cause(chosen, candidates, scored)
        stand_in = None if (status != "unexplained" or not candidates) else candidates[0]
        if stand_in is not None:
            self.horizon.ok(stand_in)
        return Outcome(scored, candidates, status, chosen, stand_in, self.judge, fit_subsample, self.sets_fitted,
                       selection, self.obs_noise, self.obs_noise_how, equivalent, multistep=self.horizon.tests,
                       larger_reading=larger)

    def _read_cause(self, chosen: Scored, candidates: list[Scored], scored: dict[tuple[str, ...], Scored]
                    ) -> tuple[str, Scored | None, list[Scored], dict[str, float] | None, tuple[str, ...] | None]:
        """How the report reads the accepted ``chosen``: (status, cause, candidates with the cause first, the
        excluded effect its common scaling stands in for, the larger set a simpler reading replaced). A common
        scaling that stands in for an excluded effect is not a cause the data can name: ``unexplained``."""
        chosen = scored[chosen.effects]
        alike = self._scaling_alike(chosen, scored)
        equivalent = ({alike[0]: alike[1]} if alike
                      else scaled_stand_in(chosen.fit.values, self.ctx.domain, self.cfg.scaling))
        excluded = equivalent is not None and not set(equivalent) <= set(self.ctx.names)
        simpler = None if excluded else self._simpler_reading(chosen, equivalent, scored)
        larger, first = (chosen.effects, simpler) if simpler is not None else (None, chosen)
        candidates = [first] + [m for m in candidates if m.effects != first.effects]  # the cause first
        if excluded:
            return "unexplained", None, candidates, equivalent, larger
        return "explained", first, candidates, None, larger

    def _simpler_reading(self, model: Scored, exact: dict[str, float] | None,
                         scored: dict[tuple[str, ...], Scored]) -> Scored | None:
        """The smallest of :func:`.scaling.smaller_readings` (of one size, the best held out first; at most
        ``multistep_candidates`` refitted on the multi-step error) that passes the tests ``model`` passed and
        predicts no worse (paired), in ``scored``: a common scaling can make a larger set fit as well as the
        true, smaller one."""
        nominal, judge, base, chosen, cap = scored[()], self.judge, self.ctx.domain, None, self.cfg.multistep_candidates
        detection = judge.detected, judge.detected_by  # settled before the verdict: re-scoring must not reset it
        smaller = smaller_readings(model.fit.values, exact, base, self.ctx.names, self.cfg.scaling)
        readings = {effect_key(list(v)): v for v in smaller}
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
