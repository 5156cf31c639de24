"""Scoring models on the held-out rows against the noise floor: the gap, its detection, and whether a
candidate accounts for it.

A model (the nominal simulator, or the simulator with fitted effects) is scored by its held-out
standardized residual: the gap is the mean squared residual above the noise floor, per signal and
in total, with episode-clustered standard errors. Two regimes:

``floor``
    the nominal gap lies above the floor's uncertainty: everything is measured against the floor;
``paired``
    the gap hides in the floor's uncertainty, but a fitted effect predicts the held-out rows
    significantly better (a paired comparison on the same rows, where sensor noise cancels):
    everything is measured against that improvement.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dr_bench.diagnosis.config import PHASES
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.data import N_SIGNALS
from dr_bench.diagnosis.fit import Fit
from dr_bench.diagnosis.noise import NoiseFloor
from dr_bench.envs.hopper import OBSERVATION_NAMES


@dataclass
class Stats:
    """A model's held-out gap: excess over the floor per signal (and per signal and phase), and SEs."""

    excess: np.ndarray  # [11] mean squared standardized residual above the floor
    se: np.ndarray  # [11] its episode-clustered standard error
    total: float  # excess summed over the signals
    se_total: float
    raw: np.ndarray  # [11] mean squared standardized residual (no floor taken off)
    raw_total: float
    by_phase: dict[str, np.ndarray]  # phase -> [11] excess, as shares of all held-out rows
    raw_by_phase: dict[str, np.ndarray]
    se_total_blocks: float = 0.0  # se_total clustered by blocks of long episodes (:func:`.data.blocks`)
    explained: float = 0.0  # share of the nominal gap this model removes
    explained_by_signal: np.ndarray = field(default_factory=lambda: np.zeros(N_SIGNALS))


@dataclass
class Scored:
    """A model scored on the held-out rows."""

    fit: Fit | None  # None for the nominal simulator
    resid: np.ndarray  # [n_held, 11] standardized
    pred: np.ndarray  # [n_held, 11] predicted next observations
    obs_noise: float = 0.0  # modelled observation noise std (absolute), when the candidate has it
    stats: Stats | None = None

    @property
    def effects(self) -> tuple[str, ...]:
        return () if self.fit is None else self.fit.effects


def ordinary_rows(baseline: np.ndarray, cut: float) -> np.ndarray:
    """[n] bool: the rows whose ``baseline`` error is at most ``cut`` times its median.

    PyBullet replays a contact from (qpos, qvel) inexactly (its solver's warm start is not in the
    recorded state), so a few rows carry most of its error. Those rows' differences between two models
    are replay noise, which leaving them out removes from a paired test. The rows are chosen by the
    baseline alone, so the rule cannot favour the model compared with it."""
    median = float(np.median(baseline))
    if not np.isfinite(cut) or median <= 0:
        return np.ones(len(baseline), dtype=bool)
    return baseline <= cut * median


def paired_rows(before: np.ndarray, after: np.ndarray, groups: np.ndarray, cut: float) -> np.ndarray:
    """[n] bool: the rows a paired comparison of ``before`` and ``after`` (per-row errors) uses: all of
    them, or its :func:`ordinary_rows` when the difference is more significant there. Where an effect
    itself makes the baseline's largest errors (a heavier leg in its fastest swings, on MuJoCo) those
    rows carry the evidence, and leaving them out would hide it."""
    every = np.ones(len(before), dtype=bool)
    keep = ordinary_rows(before, cut)
    if keep.all() or keep.sum() < 2:
        return every

    def t(rows: np.ndarray) -> float:
        diff = (before - after)[rows, None]
        return float(diff.mean() / max(cluster_se(diff, groups[rows])[0], 1e-300))

    return keep if t(keep) > t(every) else every


def detection_se(values: np.ndarray, groups: np.ndarray, blocks: np.ndarray | None) -> float:
    """The SE a test of whether there is a gap uses: the larger of the mean of ``values`` [n, 1] clustered
    by ``groups`` (episodes) and by ``blocks`` (:func:`.data.blocks`; None: by ``groups`` alone). A few long
    episodes make a poor estimate of the first."""
    se = float(cluster_se(values, groups)[0])
    return se if blocks is None else max(se, float(cluster_se(values, blocks)[0]))


def cluster_se(values: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Standard error of the mean of ``values`` [n, k] with rows clustered by ``groups``."""
    n = len(values)
    mean = values.mean(axis=0)
    _, inverse = np.unique(groups, return_inverse=True)
    sums = np.zeros((inverse.max() + 1, values.shape[1]))
    np.add.at(sums, inverse, values - mean)
    return np.sqrt((sums**2).sum(axis=0)) / n


class Judge:
    """Scores models against a noise floor; :meth:`score_all` decides the regime and the detection."""

    def __init__(self, ctx: Context, floor: NoiseFloor) -> None:
        self.ctx, self.cfg, self.floor = ctx, ctx.cfg, floor
        self.groups = ctx.data.unit[ctx.held]
        self.blocks = ctx.data.block[ctx.held]
        self.detected, self.detected_by, self.regime = False, None, "floor"
        self.detection: dict[str, Any] = {"gain": 0.0, "se": 0.0, "effects": []}  # best paired improvement

    def stats(self, model: Scored) -> Stats:
        """Excess over the floor per signal (and per signal and phase), with standard errors."""
        scale, held_stance = self.ctx.data.scale, self.ctx.held_stance
        sq = model.resid**2
        extra = (model.obs_noise / scale) ** 2 if model.obs_noise else 0.0
        excess_rows = sq - self.floor.rows - extra
        per_row = sq.sum(axis=1, keepdims=True)
        per_signal = excess_rows.mean(axis=0)
        n = len(self.ctx.held)
        masks = (held_stance, ~held_stance)
        return Stats(
            excess=per_signal, se=cluster_se(sq, self.groups), total=float(per_signal.sum()),
            se_total=float(cluster_se(per_row, self.groups)[0]),
            se_total_blocks=float(cluster_se(per_row, self.blocks)[0]),
            raw=sq.mean(axis=0), raw_total=float(sq.mean(axis=0).sum()),
            by_phase={name: (excess_rows[m].sum(axis=0) / n) if m.any() else np.zeros(N_SIGNALS)
                      for name, m in zip(PHASES, masks)},
            raw_by_phase={name: (sq[m].sum(axis=0) / n if m.any() else np.zeros(N_SIGNALS))
                          for name, m in zip(PHASES, masks)},
        )

    def paired(self, a: Scored, b: Scored, every_row: bool = False, either: bool = False) -> tuple[float, float]:
        """How much lower b's held-out squared residual is than a's (same rows, so sensor noise
        cancels), with its episode-clustered standard error; modelled observation noise included. The rows
        are :func:`paired_rows`: without those where a errs beyond ``tail_cut`` times its median, when
        that is more significant (``every_row``: all of them). ``either``: the SE is the larger of that
        and the one clustered by blocks of long episodes (what a test of whether there is a gap uses)."""
        before, after = self._per_row(a), self._per_row(b)
        keep = paired_rows(before, after, self.groups, np.inf if every_row else self.cfg.tail_cut)
        diff = (before - after)[keep, None]
        return float(diff.mean()), detection_se(diff, self.groups[keep], self.blocks[keep] if either else None)

    def paired_signal(self, a: Scored, b: Scored) -> tuple[np.ndarray, np.ndarray]:
        """Per signal: how much lower b's held-out squared residual is than a's, and its SE (the rows
        of :meth:`paired`)."""
        keep = paired_rows(self._per_row(a), self._per_row(b), self.groups, self.cfg.tail_cut)
        diff = (a.resid**2 - b.resid**2)[keep]
        return diff.mean(axis=0), cluster_se(diff, self.groups[keep])

    def _per_row(self, m: Scored) -> np.ndarray:
        """[n_held] a model's squared standardized residual summed over the signals, modelled noise included."""
        extra = ((m.obs_noise / self.ctx.data.scale) ** 2).sum() if m.obs_noise else 0.0
        return (m.resid**2).sum(axis=1) + extra

    def score_all(self, scored: dict[tuple[str, ...], Scored]) -> None:
        """Score every model (``()`` is the nominal simulator): detection, regime, explained shares.

        Detection: the nominal gap above the floor's uncertainty, or (more sensitive, as sensor noise
        cancels in a paired comparison) a fitted effect that predicts the held-out data significantly
        better. In the second case the gap is at least that improvement. Both count beyond the larger of
        the SEs by episode and by blocks of long episodes (:func:`.data.blocks`).
        """
        for m in scored.values():
            m.stats = self.stats(m)
        nominal = scored[()]
        self.detected = not self.no_gap(nominal)
        self.detected_by = "gap above the noise floor" if self.detected else None
        best, best_gain = self._best_improvement(scored)
        self.regime = "floor"
        if best is not None and not self.detected:
            self._measure_against(best, best_gain, scored)
        base = nominal.stats
        for m in scored.values():
            m.stats.explained = self.explained(m.stats, base)
            with np.errstate(divide="ignore", invalid="ignore"):
                per = 1.0 - np.maximum(m.stats.excess, 0.0) / base.excess
            m.stats.explained_by_signal = np.where(base.excess > 0, per, 0.0)

    def _best_improvement(self, scored: dict[tuple[str, ...], Scored]) -> tuple[Scored | None, float]:
        """The candidate that improves the held-out predictions most, significantly (None if none
        does), and its improvement; records the largest paired improvement in :attr:`detection`."""
        cfg, nominal = self.cfg, scored[()]
        best_gain, best = 0.0, None
        self.detection = {"gain": 0.0, "se": 0.0, "effects": []}

        def significant(gain: float, se: float) -> bool:
            return gain > max(cfg.z * se, cfg.detect_min * self.floor.total)

        for key, m in scored.items():
            if key and m.obs_noise == 0.0 and not (m.fit and m.fit.at_bound):
                gain, se = self.paired(nominal, m, either=True)
                if gain > self.detection["gain"]:
                    self.detection = {"gain": gain, "se": se, "effects": list(key)}
                # Significant on every row too: this improvement alone then shows the gap and lets
                # the multi-step test name a cause, and a gap seen only without the extreme rows (PyBullet's
                # inexactly replayed contacts) lets a stand-in through
                if (gain > best_gain and significant(gain, se)
                        and significant(*self.paired(nominal, m, every_row=True, either=True))):
                    best_gain, best = gain, m
        return best, best_gain

    def _measure_against(self, best: Scored, best_gain: float, scored: dict[tuple[str, ...], Scored]) -> None:
        """The paired regime: the gap is within the floor's uncertainty but ``best`` demonstrably
        improves the held-out predictions; measure everything against that improvement (paired,
        noise cancels), not against the uncertain floor."""
        nominal = scored[()]
        self.detected, self.detected_by = True, f"held-out improvement by {'+'.join(best.effects)}"
        self.regime = "paired"
        gain_signal, se_signal = self.paired_signal(nominal, best)
        base = nominal.stats
        base.total, base.excess, base.se = best_gain, gain_signal, se_signal
        base.se_total = self.paired(nominal, best)[1]
        scale = self.ctx.data.scale
        for key, m in scored.items():
            if not key:
                continue
            g_signal, _ = self.paired_signal(nominal, m)
            if m.obs_noise:
                g_signal = g_signal - (m.obs_noise / scale) ** 2
            m.stats.excess = gain_signal - g_signal
            m.stats.total = float(m.stats.excess.sum())
            m.stats.se = self.paired_signal(best, m)[1]
            m.stats.se_total = self.paired(best, m)[1] if m is not best else 0.0

    @staticmethod
    def explained(stats: Stats, base: Stats) -> float:
        if base.total <= 0:
            return 0.0
        return float(1.0 - max(stats.total, 0.0) / base.total)

    def no_gap(self, nominal: Scored) -> bool:
        """The nominal gap within the floor's uncertainty and z of the larger of its SEs (by episode, and by
        blocks of long episodes: a few long episodes make a poor estimate of the first)."""
        s, cfg = nominal.stats, self.cfg
        se = max(s.se_total, s.se_total_blocks)
        return s.total <= cfg.floor_tolerance * self.floor.total + cfg.z * se + 1e-10

    def carrying(self, base: Stats) -> np.ndarray:
        """[11] bool: the signals that carry the gap (a share of it, significantly)."""
        cfg = self.cfg
        return (base.excess >= cfg.share_min * max(base.total, 1e-300)) & (base.excess > cfg.z * base.se)

    def passes(self, m: Scored, nominal: Scored) -> tuple[bool, list[str]]:
        """Whether a candidate accounts for the gap down to the floor, and if not, why."""
        cfg, s, base = self.cfg, m.stats, nominal.stats
        floor_signal = self.floor.signal if self.regime == "floor" else np.zeros(N_SIGNALS)
        reasons = []
        # The SE is the candidate's own: a stand-in that misses a few contact rows by much has a wide one. Under
        # the floor the SE of a mean error is a small share of the floor, so more than a few floors is misfit.
        sampling = cfg.z * s.se_total
        if self.regime == "floor":
            sampling = min(sampling, cfg.misfit_floors * floor_signal.sum())
        limit = (1 - cfg.explained_min) * base.total + sampling + cfg.floor_tolerance * floor_signal.sum()
        if s.total > limit:
            reasons.append(f"leaves {_percent(1 - s.explained)} of the held-out gap")
        left = [
            OBSERVATION_NAMES[k] for k in np.flatnonzero(self.carrying(base))
            if s.excess[k] > cfg.signal_tolerance * base.excess[k] + cfg.z * s.se[k]
            + cfg.floor_tolerance * floor_signal[k]
        ]
        if left:
            shares = ", ".join(f"{name} {_percent(1 - s.explained_by_signal[OBSERVATION_NAMES.index(name)])}"
                               for name in left)
            reasons.append(f"leaves structure above the noise floor in signals that carry the gap ({shares} left)")
        if m.fit is not None and m.fit.at_bound:
            reasons.append(f"fitted value at a search bound ({', '.join(m.fit.at_bound)})")
        if s.explained <= 0:
            reasons.append("removes none of the gap")
        return not reasons, reasons


def _percent(share: float) -> str:
    """A share as a percentage: whole percents, two significant digits below 1 %."""
    value = 100 * share
    return f"{value:.0f}%" if abs(value) >= 1 else f"{value:.2g}%"


def rank(models: list[Scored]) -> list[Scored]:
    """Best first: most of the gap explained (to 12 decimals), then fewer effects, then the smaller raw
    residual."""
    return sorted(models, key=lambda m: (-round(m.stats.explained, 12), len(m.effects), m.stats.raw_total))

