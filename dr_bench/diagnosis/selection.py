"""The models a search scores and forward selection over them (steps 3 and 5 of the method in
:mod:`dr_bench.diagnosis.core`); :mod:`.search` builds the singles and the verdict on top.

Effects are fitted on a subsample of the fitting rows (:mod:`.fit`) and scored on the held-out rows
(:mod:`.scoring`). Forward selection starts from the best single candidate and adds, one at a time,
the effect (or group) that most improves the held-out fit, refitting the whole set jointly; it stops
when the best addition is not significant: it must remove a share of what the set leaves, by more than
``z`` standard errors of a paired comparison on the same held-out rows (where sensor noise cancels),
with every effect moved from the simulator's value (a group's members the data leave where they were
drop out of its addition). Backward elimination then drops what later additions made redundant, but
never a member the set needs to pass the floor or the multi-step test. An effect is named only when it
removes at least ``gap_share_named`` (:class:`.config.DiagnosisConfig`) of the simulator's gap; on noise-free
data, where a right set fits exactly, elimination keeps a member whose dropping more than doubles what the set
leaves, however small.
The noise floor (:mod:`.noise`) is estimated from the best single model and again from each set selection
accepts.
"""

from __future__ import annotations

import numpy as np

from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import Fit, Fitter, moved, with_values
from dr_bench.diagnosis.multistep import OBSERVATION_NOISE, HorizonCheck
from dr_bench.diagnosis.noise import estimate_floor, observation_noise
from dr_bench.diagnosis.outcome import SearchStep, effect_key
from dr_bench.diagnosis.scoring import Judge, Scored, rank
from dr_bench.domain.effects import EFFECT_GROUPS
from dr_bench.domain.parameters import DomainParameters



class ScoredModels:
    """The state one search shares between its steps, and how it fits and scores a model."""

    def __init__(self, ctx: Context) -> None:
        self.ctx, self.cfg = ctx, ctx.cfg
        self.rng = np.random.default_rng(ctx.seed)
        self.obs_noise, self.obs_noise_how = 0.0, ""
        self.judge: Judge | None = None
        self.sets_fitted = 0
        self.selected: tuple[str, ...] | None = None  # the set forward selection ends with
        self.horizon = HorizonCheck(ctx, lambda: self.judge.floor.sensor)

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

    def _rescore(self, fit: Fit, scored: dict[tuple[str, ...], Scored]) -> Scored:
        """``fit`` scored (observation noise, if in the set, modelled again) in its set's place in ``scored``."""
        scored[fit.effects] = model = self._score_model(fit)
        self.judge.score_all(scored)
        return model


class ForwardSelection(ScoredModels):
    """Forward selection of an effect set, then backward elimination (see the module's docstring)."""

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
            # (a foot mass seen mostly in stance) not significant.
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
            reason = ("removed: keeping it is not significant" if gain <= self.cfg.z * se else
                      f"removed: significant, but keeping it gains less than a member must ({self.cfg.detect_min:g} "
                      f"of the noise floor; {self.cfg.gap_share_named:g} of the simulator's gap, or on noise-free "
                      "data what the set leaves)")
            steps.append(SearchStep(model.effects, (), dict(model.fit.values) if model.fit else {},
                                       float(model.stats.explained), float(gain), float(se), float(needed), True,
                                       reason, [m.effects for _, m in without], (name,)))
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
        named = cfg.gap_share_named * max(scored[()].stats.total, 0.0)
        if not share and judge.floor.total <= cfg.noise_free * max(scored[()].stats.raw_total, 0.0):
            # noise-free data, where every change is significant and a right set fits exactly: a member
            # stays when dropping it more than doubles what the set leaves, however small a share of the
            # gap that is (a weakly seen mass beside a large change of another effect)
            named = min(named, max(larger.stats.raw_total, 0.0))
        needed = max(cfg.z * se, cfg.detect_min * judge.floor.total, named,
                     cfg.set_reduction * max(smaller.stats.total, 0.0) if share else 0.0)
        return float(gain), float(se), float(needed)

    def _group_keys(self, physical: list[str]) -> set[tuple[str, ...]]:
        return {effect_key(m) for m in self._groups(physical).values()}

    def _additions(self, scored: dict[tuple[str, ...], Scored], current: Scored, physical: list[str],
                   set_fitter: Fitter) -> list[Scored]:
        """Fit the additions worth trying to ``current``: the effects a linearized step screens best
        (an effect can hide behind a large first one and rank low on its own), the best few single
        candidates while the set fails, every group, and observation noise."""
        nominal = scored[()]
        has_noise = "observation_noise" in current.effects
        base = None if current.effects == OBSERVATION_NOISE else current
        names = self._addition_names(scored, current, physical, set_fitter, base)
        tried = [scored[self._fit_addition(scored, current, added, base, set_fitter, has_noise)]
                 for added in dict.fromkeys(names)]
        if not has_noise and self.obs_noise > 0 and self.ctx.data.has_state and "observation_noise" in self.ctx.names:
            key = effect_key(current.effects + OBSERVATION_NOISE)
            scored.setdefault(key, self._with_noise(current, nominal))
            tried.append(scored[key])
        return [m for m in tried if m.effects != current.effects]

    def _addition_names(self, scored: dict[tuple[str, ...], Scored], current: Scored, physical: list[str],
                        set_fitter: Fitter, base: Scored | None) -> list[tuple[str, ...]]:
        """The effects (and groups) :meth:`_additions` tries adding to ``current`` (``base``: None where
        ``current`` is observation noise alone), best first; an addition may repeat."""
        cfg, judge, nominal = self.cfg, self.judge, scored[()]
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
        return names

    def _fit_addition(self, scored: dict[tuple[str, ...], Scored], current: Scored, added: tuple[str, ...],
                      base: Scored | None, set_fitter: Fitter, has_noise: bool) -> tuple[str, ...]:
        """``current`` with ``added`` fitted and scored into ``scored`` unless it is there; returns its key
        (that of a smaller addition where some of ``added`` did not move)."""
        nominal = scored[()]
        key = effect_key(current.effects + added)
        if key in scored:
            return key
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
        return key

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
