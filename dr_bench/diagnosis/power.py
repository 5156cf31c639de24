"""How strongly data show a change of the simulator: lambda, the noncentrality of an oracle's paired test
on the held-out rows, and that test's power.

Definition. Take two models of the diagnosis' held-out rows: T, the true one, and M, another (the
simulator as given, or T with one effect changed). Their standardized one-step residuals are
r_T = (pred_T - target) / scale, the data's noise under T, and r_M = r_T + D with

    D_t = (pred_M,t - pred_T,t) / scale        [11 signals per row t]

the change of the predictions. The diagnosis' paired comparison (:meth:`.scoring.Judge.paired`) tests
the per-row drop in squared error from M to T,

    d_t = |r_M,t|^2 - |r_T,t|^2 = |D_t|^2 + 2 D_t . r_T,t

by its mean over the rows against SE, the larger of its episode- and block-clustered standard errors
(:func:`.scoring.detection_se`). The noise term has mean zero, so the expected mean is mean_t |D_t|^2, and

    lambda = (mean_t |D_t|^2 / SE(d))^2

is the expected squared t-statistic of that test for an oracle that knows T's values. An oracle that
rejects M when mean d > z_alpha SE has power Phi(sqrt(lambda) - z_alpha) (:func:`oracle_power`; mean d / SE
taken as normal with unit variance, as the diagnosis' z-tests take it). The report's level is
one-sided alpha = 1 - Phi(z) at the config's ``z``: :func:`report_alpha`.

The rows are the diagnosis' held-out rows: all of them, or those whose error under M is at most
``tail_cut`` times its median (:func:`.scoring.ordinary_rows`), whichever gives the larger lambda, as
the paired test itself uses the more significant of the two (:func:`.scoring.paired_rows`).

Along a line of changes D(s) = s D_1 (a small change of one parameter: the predictions are linear in it),
d(s) = s^2 |D_1|^2 + s 2 D_1 . r_T, and from each clustering's centred sums A_g, B_g of the two terms

    lambda(s) = s^4 mean|D_1|^2^2 n^2 / max over clusterings of sum_g (s^2 A_g + s B_g)^2

in closed form (:class:`PairedLine`). Where the noise term dominates SE, lambda grows as s^2; where the
change's own spread over episodes does (noise-free data), it levels off at mean(a)^2 / SE(a)^2: a
clustered test cannot be surer than the change's consistency from episode to episode.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from backends.base import PhysicsBackend
from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import with_values
from dr_bench.diagnosis.scoring import ordinary_rows
from dr_bench.domain.parameters import DomainParameters
from dr_bench.transitions.npz import Transitions


def report_alpha(z: float) -> float:
    """The one-sided level of a test at ``z`` standard errors (the diagnosis' ``z``: 3 gives 0.00135)."""
    return 1.0 - NormalDist().cdf(z)


def oracle_power(lam: float, alpha: float) -> float:
    """Phi(sqrt(lambda) - z_alpha): the power of the oracle's one-sided paired test at level ``alpha``."""
    return NormalDist().cdf(math.sqrt(max(lam, 0.0)) - NormalDist().inv_cdf(1.0 - alpha))


def _centred_sums(values: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Per cluster: the sum of ``values`` [n] less the cluster's share of their mean (what cluster_se squares)."""
    _, inverse = np.unique(groups, return_inverse=True)
    sums = np.zeros(inverse.max() + 1)
    np.add.at(sums, inverse, values - values.mean())
    return sums


@dataclass
class PairedLine:
    """The oracle's paired statistic for changes s D_1 on a set of rows (module docstring): lambda(s) in
    closed form, for any s (negative: the other direction)."""

    strength: float  # mean |D_1|^2 over the rows
    sums: list[tuple[np.ndarray, np.ndarray]]  # per clustering: centred cluster sums of |D_1|^2, 2 D_1 . r_T
    n: int

    @classmethod
    def of(cls, change: np.ndarray, noise: np.ndarray, groups: np.ndarray, blocks: np.ndarray | None) -> PairedLine:
        """``change`` D_1 and ``noise`` r_T [n, 11] on the rows, clustered by ``groups`` and ``blocks``."""
        a, b = (change**2).sum(axis=1), 2.0 * (change * noise).sum(axis=1)
        clusterings = [groups] if blocks is None else [groups, blocks]
        return cls(float(a.mean()), [(_centred_sums(a, g), _centred_sums(b, g)) for g in clusterings], len(a))

    def lam(self, s: float = 1.0) -> float:
        se2 = max(float(((s * s * a + s * b) ** 2).sum()) for a, b in self.sums) / self.n**2
        signal = (s * s * self.strength) ** 2
        if se2 <= 0:
            return math.inf if signal > 0 else 0.0
        return signal / se2


def paired_lines(change: np.ndarray, noise: np.ndarray, before: np.ndarray, groups: np.ndarray,
                 blocks: np.ndarray | None, tail_cut: float) -> list[PairedLine]:
    """The :class:`PairedLine` of every held-out row and of the ordinary ones (``before``: each row's
    squared error under M, [n]; the same set when no row is left out)."""
    lines = [PairedLine.of(change, noise, groups, blocks)]
    keep = ordinary_rows(before, tail_cut)
    if not keep.all() and keep.sum() >= 2:
        lines.append(PairedLine.of(change[keep], noise[keep], groups[keep], None if blocks is None else blocks[keep]))
    return lines


def line_lambda(lines: list[PairedLine], s: float = 1.0) -> float:
    """lambda at ``s``: the larger over the row sets (as the paired test takes the more significant)."""
    return max(line.lam(s) for line in lines)


def paired_lambda(pred_m: np.ndarray, pred_t: np.ndarray, target: np.ndarray, scale: np.ndarray,
                  groups: np.ndarray, blocks: np.ndarray | None, tail_cut: float) -> float:
    """lambda of the module's docstring for predictions of M and T [n, 11] of the rows' ``target``."""
    change, noise = (pred_m - pred_t) / scale, (pred_t - target) / scale
    before = ((change + noise) ** 2).sum(axis=1)
    return line_lambda(paired_lines(change, noise, before, groups, blocks, tail_cut))


def case_lambdas(real: Transitions, sim: PhysicsBackend, base: DomainParameters, effects: Mapping[str, float],
                 cfg: DiagnosisConfig | None = None, seed: int = 0) -> dict[str, float]:
    """lambda of a case whose data ``real`` were made with ``effects`` (name -> true value) added to
    ``base``, on the held-out rows a diagnosis with ``cfg`` and ``seed`` scores: under key ``"set"``, M the
    simulator as ``base`` gives it; under each replayed effect's name, M the truth with that effect alone
    back at ``base``'s value (the weakest effect of a case has the smallest). The observation noise is not
    replayed (it is in the data's noise)."""
    cfg = cfg or DiagnosisConfig()
    ctx = Context.build(real, sim, base, list(effects), cfg, seed)
    data, held = ctx.data, ctx.held
    replayed = {n: float(v) for n, v in effects.items() if n != "observation_noise"}
    domains = [with_values(base, replayed), base,
               *(with_values(base, {n: v for n, v in replayed.items() if n != name}) for name in replayed)]
    truth, *others = ctx.replayer.predict_many(domains, held)
    groups, blocks = data.unit[held], data.block[held]
    lams = [paired_lambda(m, truth, data.target[held], data.scale, groups, blocks, cfg.tail_cut) for m in others]
    return dict(zip(["set", *replayed], lams))


def reading_lambda(real: Transitions, sim: PhysicsBackend, base: DomainParameters, effects: Mapping[str, float],
                   reading: Mapping[str, float], cfg: DiagnosisConfig | None = None, seed: int = 0) -> float:
    """lambda of a case (as :func:`case_lambdas`) with M a reading of it: ``base`` with ``reading``'s values
    (a report's named set, as fitted). Below ``DiagnosisConfig.detection_lambda`` no test at the report's
    level tells that reading from the truth on these rows: a withheld effect's stand-in the data cannot
    refuse. The observation noise is in neither model (it is in the data's noise)."""
    cfg = cfg or DiagnosisConfig()
    ctx = Context.build(real, sim, base, list(effects), cfg, seed)
    data, held = ctx.data, ctx.held
    truth, named = ctx.replayer.predict_many(
        [with_values(base, {n: float(v) for n, v in values.items() if n != "observation_noise"})
         for values in (effects, reading)], held)
    return paired_lambda(named, truth, data.target[held], data.scale, data.unit[held], data.block[held],
                         cfg.tail_cut)
