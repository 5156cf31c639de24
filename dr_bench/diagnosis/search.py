"""The search over the candidate library: every effect alone, then pairs when no single effect
accounts for the gap, then the verdict (steps 3 to 6 of the method in :mod:`dr_bench.diagnosis.core`).

Effects are fitted on a subsample of the fitting rows (:mod:`.fit`) and scored on the held-out rows
(:mod:`.scoring`); the noise floor (:mod:`.noise`) is estimated from the best single model, and again
from the best pair when a pair beats it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import Fit, Fitter, moved, with_values
from dr_bench.diagnosis.noise import estimate_floor, observation_noise
from dr_bench.diagnosis.scoring import Judge, Scored, rank
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import DomainParameters

OBSERVATION_NOISE = ("observation_noise",)


@dataclass
class Outcome:
    """What the search found: every model kept, the ranked candidates and the verdict."""

    scored: dict[tuple[str, ...], Scored]  # () is the nominal simulator
    candidates: list[Scored]  # best first
    status: str  # "explained", "unexplained" or "no_gap"
    chosen: Scored | None  # the cause, when explained
    stand_in: Scored | None  # the best candidate, when unexplained
    judge: Judge
    fit_subsample: int  # fitting rows the single effects were fitted on
    pairs_tried: int
    obs_noise: float  # the observation_noise effect's std (absolute)
    obs_noise_how: str  # how it was estimated

    @property
    def nominal(self) -> Scored:
        return self.scored[()]

    @property
    def after_model(self) -> Scored | None:
        """The model the gap is shown after: the cause, else the best stand-in."""
        return self.chosen or self.stand_in


class Search:
    """Fits and scores the candidate library of one diagnosis (see the module's docstring)."""

    def __init__(self, ctx: Context) -> None:
        self.ctx, self.cfg = ctx, ctx.cfg
        self.rng = np.random.default_rng(ctx.seed)
        self.obs_noise, self.obs_noise_how = 0.0, ""
        self.judge: Judge | None = None

    def run(self) -> Outcome:
        ctx, cfg = self.ctx, self.cfg
        n_fit = cfg.fit_rows if ctx.replayer.batched else cfg.fit_rows_unbatched
        fit_sub = np.sort(self.rng.choice(ctx.fit_rows, min(n_fit, len(ctx.fit_rows)), replace=False))
        fitter = Fitter(ctx.replayer, ctx.data, ctx.domain, fit_sub)
        pair_sub = np.sort(self.rng.choice(fit_sub, max(1, int(cfg.pair_rows_fraction * len(fit_sub))), replace=False))
        pair_fitter = Fitter(ctx.replayer, ctx.data, ctx.domain, pair_sub)
        physical = [n for n in ctx.names if n != "observation_noise"]
        scored = self._singles(fitter, physical)
        pairs_tried = 0
        singles_ranked = rank([m for k, m in scored.items() if len(k) == 1])
        if self.judge.detected and singles_ranked:
            pairs = self._pairs_to_fit(scored, singles_ranked, physical, pair_fitter)
            pairs_tried = self._fit_pairs(scored, pairs, pair_fitter)
            self._refloor(scored)
            self.judge.score_all(scored)
            self._prune_pairs(scored)
        return self._verdict(scored, len(fit_sub), pairs_tried)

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

    # --------------------------------------------------------------------------------- singles
    def _singles(self, fitter: Fitter, physical: list[str]) -> dict[tuple[str, ...], Scored]:
        """Every physical effect fitted alone and scored; the floor from the best; observation noise
        (estimated, not fitted) as a candidate of its own."""
        singles = {name: fitter.fit_single(name) for name in physical}
        nominal = self._score_model(None)
        scored: dict[tuple[str, ...], Scored] = {(): nominal}
        for name, fit in singles.items():
            scored[(name,)] = self._score_model(fit)
        self._floor(self._best(scored))
        if "observation_noise" in self.ctx.names:
            fit = Fit(OBSERVATION_NOISE, {"observation_noise": self.obs_noise}, float("nan"))
            scored[OBSERVATION_NOISE] = Scored(fit, nominal.resid, nominal.pred, self._modelled_noise())
        self.judge.score_all(scored)
        return scored

    # ----------------------------------------------------------------------------------- pairs
    def _pairs_to_fit(self, scored: dict[tuple[str, ...], Scored], singles_ranked: list[Scored],
                      physical: list[str], pair_fitter: Fitter) -> list[tuple[Scored, Scored]]:
        """Pairs to try: of the best few when the best effect alone fails; the best effect with the
        partners a linearized step screens best; observation noise with the physics."""
        cfg, judge = self.cfg, self.judge
        first = singles_ranked[0]
        pairs: list[tuple[Scored, Scored]] = []
        if not judge.passes(first, scored[()])[0]:
            top = [m for m in singles_ranked[: cfg.pair_top] if m.stats.explained > 0]
            pairs += [(top[i], top[j]) for i in range(len(top)) for j in range(i + 1, len(top))]
        # Partners of the best effect, screened by the improvement one linearized step would give on
        # top of it (a second effect can hide behind a large first one and rank low on its own).
        others = [scored[(n,)] for n in physical if (n,) != first.effects and (n,) in scored]
        if first.effects != OBSERVATION_NOISE and others:
            gains = pair_fitter.screen_partners(first.fit, [m.fit for m in others])
            ranked = sorted(zip(gains, others), key=lambda g: -g[0])
            pairs += [(first, m) for g, m in ranked[: cfg.partners] if g > 0]
        if OBSERVATION_NOISE in scored and self.obs_noise > 0 and self.ctx.data.has_state:
            noise = scored[OBSERVATION_NOISE]
            if first is noise:  # the noise hides the physics: pair it with the effects that improve most
                physical_ranked = sorted(others, key=lambda m: -judge.paired(scored[()], m)[0])
                pairs += [(noise, m) for m in physical_ranked[: cfg.partners]]
            else:
                pairs += [(first, noise)]
        return pairs

    def _fit_pairs(self, scored: dict[tuple[str, ...], Scored], pairs: list[tuple[Scored, Scored]],
                   pair_fitter: Fitter) -> int:
        """Fit and score each new pair (a pair with observation noise adds the estimate to the other
        effect's fit); returns how many were tried."""
        seen: set[tuple[str, ...]] = set()
        tried = 0
        for a, b in pairs:
            key = tuple(sorted(a.effects + b.effects, key=list(EFFECTS).index))
            if key in seen or len(set(key)) < 2:
                continue
            seen.add(key)
            if "observation_noise" in key:
                other = a if b.effects == OBSERVATION_NOISE else b
                values = {**other.fit.values, "observation_noise": self.obs_noise}
                fit = Fit(key, {k: values[k] for k in key}, other.fit.fit_loss, 0, list(other.fit.at_bound))
                scored[key] = Scored(fit, other.resid, other.pred, self._modelled_noise())
            else:
                fit = pair_fitter.fit_pair(a.fit, b.fit)
                scored[fit.effects] = self._score_model(fit)
            tried += 1
        return tried

    def _refloor(self, scored: dict[tuple[str, ...], Scored]) -> None:
        """A physical pair that beats the model the floor came from gives the floor again."""
        new_best = self._best(scored)
        if new_best.effects != self.judge.floor.model and len(new_best.effects) == 2 and \
                "observation_noise" not in new_best.effects:
            self._floor(new_best)

    def _prune_pairs(self, scored: dict[tuple[str, ...], Scored]) -> None:
        """Drop a pair unless it removes a good share of what its better effect leaves, significantly,
        with both effects moved from the simulator's values."""
        cfg, judge = self.cfg, self.judge
        floor_total = judge.floor.total
        for key in [k for k in scored if len(k) == 2]:
            pair = scored[key]
            better = min([scored[(n,)] for n in key if (n,) in scored], key=lambda m: m.stats.total)
            left = max(better.stats.total, 0.0)
            gain, se = judge.paired(better, pair)
            if pair.obs_noise and not better.obs_noise:  # modelled noise: no paired evidence
                gain, se = better.stats.total - pair.stats.total, pair.stats.se_total
            enough = max(cfg.z * se, cfg.detect_min * floor_total, 1e-4 * max(scored[()].stats.total, 0.0))
            both_moved = all(moved(n, pair.fit.values[n], self.ctx.domain) for n in key)
            if not (gain >= cfg.pair_reduction * left and gain > enough and both_moved):
                del scored[key]

    # --------------------------------------------------------------------------------- verdict
    def _verdict(self, scored: dict[tuple[str, ...], Scored], fit_subsample: int, pairs_tried: int) -> Outcome:
        judge = self.judge
        candidates = rank([m for k, m in scored.items() if k])
        status, chosen = "unexplained", None
        if not judge.detected:
            status = "no_gap"
        elif judge.regime == "paired":
            # A gap smaller than the floor's uncertainty: an effect demonstrably improves the held-out
            # predictions, but what it leaves cannot be compared with the floor, so a cause cannot be
            # told from a stand-in: the best candidate is reported as the best stand-in.
            pass
        else:
            chosen = next((m for m in candidates if judge.passes(m, scored[()])[0]), None)
            status = "explained" if chosen is not None else status
        stand_in = None if (status != "unexplained" or not candidates) else candidates[0]
        return Outcome(scored, candidates, status, chosen, stand_in, judge, fit_subsample, pairs_tried,
                       self.obs_noise, self.obs_noise_how)
