"""The multi-step test: does a model leave an error that grows over a horizon, beyond what sensor noise
gives? It has power where the one-step gap hides in the noise floor's uncertainty.

Why it has power: replayed from a recorded state x_t + e_t for K steps with the recorded actions, a
model f leaves at step K the residual

    r_K = f^K(x_t + e_t) - (x_{t+K} + e_{t+K}) = J_K e_t - e_{t+K} + m_K

where m_K, the model's own error, grows with K (a wrong mass or gain gives a wrong acceleration, hence a
velocity error about K times and a position error about K^2 times the one-step one), while the noise
terms stay of the order of the sensor noise (J_K: the K-step map's Jacobian). So the error-to-noise ratio
is far larger at K = 8 than at K = 1.

The floor is simulated from the model under test, not assumed: the same starts are replayed once more
from x_t + e_t + e' (e' drawn with the estimated sensor noise) and compared with the first replay plus
fresh end noise, which gives J_K e' - e'' with the same distribution as the noise part of r_K, contact
nonlinearity included. The statistic is the mean over starts of |r_K|^2 minus that simulated floor
(standardized signals, averaged over the 11); its standard error is clustered by episode. A model whose
excess is not significantly positive shows no error the horizon can find. The simulator as given shows a gap
only beyond the larger of that SE and the one clustered by blocks of long episodes (:func:`.data.blocks`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import Fit, with_values
from dr_bench.diagnosis.multistep_fit import HorizonFitter
from dr_bench.diagnosis.scoring import Scored, cluster_se, detection_se, paired_rows
from dr_bench.domain.parameters import DomainParameters
from dr_bench.envs.hopper import state_to_observation

OBSERVATION_NOISE = ("observation_noise",)
#: the report's ``detected_by`` where only the multi-step test shows the gap
MULTISTEP_DETECTION = "the multi-step test (the one-step gap is within the floor's uncertainty)"
Models = dict[tuple[str, ...], Scored]


@dataclass
class MultiStep:
    """One model's K-step error against its simulated noise floor (standardized MS units)."""

    steps: int  # K, the horizon in control steps
    error: float  # mean over starts of the squared K-step error
    floor: float  # mean over starts of the simulated floor
    se: float  # episode-clustered SE of error - floor
    starts: int
    errors: np.ndarray = field(default=None, repr=False)  # [starts] squared K-step error of each start
    groups: np.ndarray = field(default=None, repr=False)  # [starts] split unit (episode) of each start
    se_blocks: float = 0.0  # SE of error - floor clustered by blocks of long episodes (= se where they are short)
    blocks: np.ndarray = field(default=None, repr=False)  # [starts] block of each start (:func:`.data.blocks`)

    @property
    def excess(self) -> float:
        return self.error - self.floor

    @property
    def se_detect(self) -> float:
        """The SE a test of whether there is a gap uses: the larger of ``se`` and ``se_blocks``."""
        return max(self.se, self.se_blocks)

    def as_dict(self) -> dict[str, float | int]:
        return {"steps": self.steps, "error": self.error, "floor": self.floor, "excess": self.excess,
                "se": self.se, "se_blocks": self.se_blocks, "starts": self.starts}


def horizon_starts(ctx: Context, steps: int, limit: int, rows: np.ndarray | None = None) -> np.ndarray:
    """Rows (default: the held-out ones) whose episode lasts at least ``steps`` more rows; a seeded
    sample of ``limit``."""
    rows = ctx.held if rows is None else rows
    rows = rows[remaining_rows(ctx, rows) >= steps]
    if len(rows) > limit:
        rows = np.sort(np.random.default_rng(ctx.seed + 2).choice(rows, limit, replace=False))
    return rows


def multistep(ctx: Context, domain: DomainParameters, sensor: np.ndarray, rows: np.ndarray,
              steps: tuple[int, ...], obs_noise: float = 0.0) -> list[MultiStep]:
    """The K-step error (each K in ``steps``, from one rollout of the longest) of the simulator in
    ``domain`` from ``rows``, and its simulated floor under the sensor-noise variance ``sensor`` ([11],
    standardized, observation order); ``obs_noise`` (absolute std) is a modelled observation noise.
    Horizon K is scored on the starts whose episode lasts K more rows: a start is rolled out past its
    episode's end (with the next rows' actions), but a step depends only on the actions before it, so
    what is read is exact."""
    data, replayer = ctx.data, ctx.replayer
    horizon = max(steps)
    applied = replayer.applied_actions(domain.action_delay)
    last = len(applied) - 1
    ctrl = applied[np.minimum(rows[:, None] + np.arange(horizon), last)]
    qpos0, qvel0 = data.qpos[rows], data.qvel[rows]
    rng = np.random.default_rng(ctx.seed + 3)  # the same draws for every model: a paired comparison
    sigma = np.sqrt(np.maximum(sensor, 0.0))
    start_noise = rng.normal(size=(len(rows), len(sigma))) * sigma
    end_noise = rng.normal(size=(len(rows), len(steps), len(sigma))) * sigma
    qpos1, qvel1 = data.perturbed_states(rows, start_noise)
    q, v = replayer.rollout(domain, np.concatenate([qpos0, qpos1]), np.concatenate([qvel0, qvel1]),
                            np.concatenate([ctrl, ctrl]))
    at = np.array(steps) - 1
    obs = state_to_observation(q[:, at], v[:, at])  # [2n, len(steps), 11]
    replay, perturbed = obs[: len(rows)], obs[len(rows):]
    target = data.target[np.minimum(rows[:, None] + at, len(data.target) - 1)]
    error = (((replay - target) / data.scale) ** 2).mean(axis=2)
    floor = (((perturbed - replay) / data.scale + end_noise) ** 2).mean(axis=2)
    if obs_noise:
        floor = floor + ((obs_noise / data.scale) ** 2).mean()
    lasting = remaining_rows(ctx, rows)
    groups, blocks = data.unit[rows], data.block[rows]
    points = []
    for i, k in enumerate(steps):
        keep = lasting >= k
        excess = (error[keep, i] - floor[keep, i])[:, None]
        se, se_blocks = (float(cluster_se(excess, g[keep])[0]) for g in (groups, blocks))
        points.append(MultiStep(int(k), float(error[keep, i].mean()), float(floor[keep, i].mean()), se,
                                int(keep.sum()), error[keep, i], groups[keep], se_blocks, blocks[keep]))
    return points


def remaining_rows(ctx: Context, rows: np.ndarray) -> np.ndarray:
    """How many more rows each of ``rows`` has in its episode."""
    data = ctx.data
    stops = np.array([data.bounds[e][1] for e in data.episode[rows]], dtype=int).reshape(-1)
    return stops - rows


def paired_gain(before: list[MultiStep], after: list[MultiStep], tail_cut: float = np.inf,
                either: bool = False) -> tuple[float, float]:
    """How much better ``after`` predicts than ``before`` (paired over the same starts) at the horizon
    where the gain is most significant, and its SE; without the starts where ``before`` errs beyond
    ``tail_cut`` times its median when that is more significant (:func:`.scoring.paired_rows`). The SE is
    clustered by episode; with ``either``, the larger of that and the one clustered by blocks."""
    gains = []
    for b, a in zip(before, after):
        keep = paired_rows(b.errors, a.errors, b.groups, tail_cut)
        diff = (b.errors - a.errors)[keep, None]
        blocks = b.blocks[keep] if either and b.blocks is not None else None
        gains.append((float(diff.mean()), detection_se(diff, b.groups[keep], blocks)))
    return max(gains, key=lambda g: g[0] / max(g[1], 1e-300))


def improves(before: list[MultiStep], after: list[MultiStep], z: float, tail_cut: float = np.inf,
             either: bool = False) -> bool:
    """Whether ``after`` predicts some horizon significantly better than ``before`` (paired over the
    same starts, so sensor noise cancels and the estimated floor plays no part); ``either``: beyond both
    SEs (:func:`paired_gain`)."""
    gain, se = paired_gain(before, after, tail_cut, either)
    return gain > z * se


def passes(points: list[MultiStep], z: float, floor_tolerance: float, reference: list[MultiStep] | None = None,
           share: float = 0.0, leave: float = 1.0) -> bool:
    """No horizon shows an error significantly above the simulated floor, beyond the floor's tolerance
    and ``share`` of the ``reference`` model's excess there (a fit is only as exact as its stopping rule);
    and at some horizon where the reference's excess is significant (the most significant one when none
    is), at most ``leave`` of it is left: a stand-in that removes a little of a weakly seen gap does not pass
    for want of power, while a cause may leave more at one horizon where the floor's own error is of that
    size."""
    allowed = [share * max(r.excess, 0.0) for r in reference] if reference else [0.0] * len(points)
    if not all(p.excess <= z * p.se + floor_tolerance * p.floor + a for p, a in zip(points, allowed)):
        return False
    if not reference:
        return True
    seen = [i for i, r in enumerate(reference) if r.excess > z * r.se]
    if not seen:
        seen = [max(range(len(reference)), key=lambda i: reference[i].excess / max(reference[i].se, 1e-300))]
    return any(points[i].excess <= leave * max(reference[i].excess, 0.0) + allowed[i] for i in seen)


def horizon_passes(tests: dict[tuple[str, ...], list[MultiStep]], key: tuple[str, ...], cfg: DiagnosisConfig) -> bool:
    """The multi-step test of model ``key`` in ``tests`` (() the simulator as given). Both ways conservative:
    the simulator as given fails (shows a gap) only beyond ``multistep_detect_tolerance`` of its floor, as
    the sensor noise behind the floor is itself estimated, and beyond the larger of its two SEs; a candidate
    passes only within the tighter ``multistep_floor_tolerance``, beyond which it may leave
    ``multistep_fit_share`` of the simulator's excess at each horizon (a fitted value is never exact, and 16
    steps magnify its error), and at most ``multistep_leave`` of it at some horizon where the simulator's
    excess is significant."""
    if not key:
        either = [replace(p, se=p.se_detect) for p in tests[key]]
        return passes(either, cfg.z, cfg.multistep_detect_tolerance)
    return passes(tests[key], cfg.z, cfg.multistep_floor_tolerance, tests.get(()), cfg.multistep_fit_share,
                  cfg.multistep_leave)


@dataclass
class GrowStep:
    """A kept addition of :meth:`HorizonCheck.grow`: the set after it, what was added, the paired
    multi-step gain over the set before (and its SE), and every addition fitted at that step."""

    model: Scored
    added: tuple[str, ...]
    gain: float
    se: float
    tried: list[tuple[str, ...]]


class HorizonCheck:
    """The multi-step test of a diagnosis' models (each tested once, kept in :attr:`tests`) and the refits
    of candidates on the multi-step error (:class:`.multistep_fit.HorizonFitter`) that come before it."""

    def __init__(self, ctx: Context, sensor: Callable[[], np.ndarray]) -> None:
        self.ctx, self.cfg, self._sensor = ctx, ctx.cfg, sensor
        self.tests: dict[tuple[str, ...], list[MultiStep]] = {}
        self._fitter: HorizonFitter | None = None
        self._polished: set[tuple[str, ...]] = set()
        # the starts that last the shortest horizon (each horizon is scored on those that last it) and the
        # horizons with enough of them: the same for every model, so the comparisons are paired
        self._rows = horizon_starts(ctx, min(self.cfg.multistep_steps), self.cfg.multistep_starts)
        lasting = remaining_rows(ctx, self._rows)
        least = self.cfg.multistep_min_starts
        self._steps = tuple(k for k in self.cfg.multistep_steps if (lasting >= k).sum() >= least)

    def ok(self, model: Scored | None) -> bool | None:
        """Whether ``model`` (None: the simulator as given) passes; None when the held-out episodes are
        too short for the test."""
        cfg, ctx = self.cfg, self.ctx
        key = model.effects if model is not None else ()
        if key not in self.tests:
            if not self._steps:
                return None
            values = {k: v for k, v in model.fit.values.items() if k != "observation_noise"} if model and model.fit else {}
            domain = with_values(ctx.domain, values) if values else ctx.domain
            self.tests[key] = multistep(ctx, domain, self._sensor(), self._rows, self._steps,
                                        model.obs_noise if model is not None else 0.0)
        if key and () not in self.tests:
            self.ok(None)
        return horizon_passes(self.tests, key, cfg)

    def fitter(self) -> HorizonFitter | None:
        """The fitter on the multi-step error, over fitting rows; None when the episodes are too short."""
        cfg, ctx = self.cfg, self.ctx
        if self._fitter is None:
            rows = horizon_starts(ctx, cfg.multistep_fit_steps, cfg.multistep_starts, ctx.fit_rows)
            if len(rows) >= cfg.multistep_min_starts:
                self._fitter = HorizonFitter(ctx.replayer, ctx.data, ctx.domain, rows, cfg.multistep_fit_steps,
                                             cfg.fit)
        return self._fitter

    def polish(self, model: Scored, scored: Models, rescore: Callable[[Fit, Models], Scored]) -> Scored:
        """``model`` refitted on the multi-step error (free of the bias sensor noise gives a one-step
        fit) and re-scored in its place in ``scored`` by ``rescore``; once per set."""
        if model.fit is None or model.effects in self._polished or self.fitter() is None:
            return model
        self._polished.add(model.effects)
        return rescore(self.fitter().polish(model.fit), scored)

    def screen(self, scored: Models, rescore: Callable[[Fit, Models], Scored]) -> list[Scored]:
        """For a gap the one-step fits cannot place (none improves the one-step predictions significantly,
        or none that does passes): the single effects screened on the multi-step error (one probe each),
        the best few refitted on it."""
        fitter = self.fitter()
        singles = [m for k, m in scored.items() if len(k) == 1 and k != OBSERVATION_NOISE and m.fit is not None]
        if fitter is None or not singles:
            return []
        gains = fitter.screen_partners(Fit((), {}, float("nan")), [m.fit for m in singles])
        best = [m for g, m in sorted(zip(gains, singles), key=lambda p: -p[0]) if g > 0][: self.cfg.multistep_candidates]
        return [self.polish(m, scored, rescore) for m in best]

    def grow(self, model: Scored, singles: Models, score: Callable[[Fit], Scored],
             past_pass: bool = False) -> tuple[Scored, list[GrowStep]]:
        """Forward selection on the multi-step error, from a candidate that fails the test because part of
        the gap hides in the one-step noise (a thigh mass beside a torso mass under 5 % sensor noise): the
        ``singles`` a linearized step on the K-step error screens best are added one at a time, refitted
        jointly on that error and scored by ``score``; an addition is kept when it predicts the horizon
        significantly better (paired), at most ``multistep_grow`` of them, until the set passes. With
        ``past_pass``, a set that passes grows too (what it leaves may be within the test's tolerance and
        still be an effect), but an addition must also remove ``multistep_extend_share`` of the simulator's
        excess: at zero noise a 1e-15 gain is significant. Returns the last set kept and the steps."""
        cfg, fitter, current, steps = self.cfg, self.fitter(), model, []
        needed = 0.0
        if past_pass and self.ok(current) is not None:
            needed = cfg.multistep_extend_share * max(p.excess for p in self.tests[()])
        while (fitter is not None and current.fit is not None and len(steps) < cfg.multistep_grow
               and (past_pass or self.ok(current) is False)):
            others = [m for k, m in singles.items() if k[0] not in current.effects and m.fit is not None]
            gains = fitter.screen_partners(current.fit, [m.fit for m in others])
            ranked = [m.effects for g, m in sorted(zip(gains, others), key=lambda p: -p[0]) if g > 0]
            tried = []
            for added in ranked[: cfg.multistep_candidates]:
                grown = score(fitter.fit_set(current.fit, added))
                self.tests.pop(grown.effects, None)  # a test of the set as fitted before is not this fit's
                if self.ok(grown) is not None:
                    tried.append((*paired_gain(self.tests[current.effects], self.tests[grown.effects], cfg.tail_cut),
                                  grown))
            best = max(tried, key=lambda t: t[0] / max(t[1], 1e-300), default=None)
            if best is None or best[0] <= max(cfg.z * best[1], needed):
                break
            steps.append(GrowStep(best[2], tuple(n for n in best[2].effects if n not in current.effects), best[0],
                                  best[1], [t[2].effects for t in tried]))
            current = best[2]
        return current, steps

    def _gains(self, model: Scored, z: float | None = None, either: bool = False) -> bool:
        return (self.ok(None) is not None and self.ok(model) is not None
                and improves(self.tests[()], self.tests[model.effects], self.cfg.z if z is None else z,
                             self.cfg.tail_cut, either))

    def first_cause(self, tried: list[Scored], z: float | None = None) -> Scored | None:
        """The first of ``tried`` that predicts the horizon better than the simulator as given by ``z``
        SE (paired; None: the config's ``z``) and passes the test."""
        return next((m for m in tried if self._gains(m, z) and self.ok(m)), None)

    def any_gain(self, tried: list[Scored]) -> bool:
        """Whether one of ``tried`` predicts the horizon significantly better than the simulator as given,
        beyond both SEs: this shows a gap, as the simulator's own test does (:func:`horizon_passes`)."""
        return any(self._gains(m, either=True) for m in tried)
