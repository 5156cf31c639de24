"""Statistics that can tell configurations apart with few seeds, from rliable (Agarwal et al. 2021, "Deep
reinforcement learning at the edge of the statistical precipice", NeurIPS; github.com/google-research/rliable).

- The interquartile mean (IQM: the mean of the middle 50 % of runs) with a 95 % stratified-bootstrap
  interval: robust to one outlying seed, and tighter than the median.
- The probability of improvement P(X > Y): the chance that a run of configuration X scores higher than a run
  of Y (the Mann-Whitney U statistic over all pairs, ties counted half), with its bootstrap interval.
- Performance profiles: the fraction of runs scoring above each threshold tau, with bootstrap bands.

Scores are one number per run (:mod:`dr_bench.experiments.scores`); the kit's benchmark has one
task, so a score matrix is [runs, 1]. Bootstraps are seeded, so the same runs give the same intervals.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.text import Text
from rliable import library as rly
from rliable import metrics
from scipy import stats

from dr_bench.io import atomic_write

REPS = 20_000  # bootstrap resamples (rliable's default is 50,000; 20,000 keeps the interval ends within ~1 %)
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 0


def _scores(values: Sequence[float]) -> np.ndarray:
    scores = np.asarray(values, dtype=np.float64).reshape(-1, 1)
    if scores.size == 0 or not np.all(np.isfinite(scores)):
        raise ValueError(f"scores must be finite numbers, at least one, got {list(values)}")
    return scores


class _SeededGlobalRandom:
    """Seeds numpy's global generator for a block and puts its state back after: parts of rliable's
    bootstraps draw from it whatever random_state they are given."""

    def __init__(self, seed: int) -> None:
        self.seed = seed

    def __enter__(self) -> None:
        self.saved = np.random.get_state()
        np.random.seed(self.seed)

    def __exit__(self, *exc: object) -> None:
        np.random.set_state(self.saved)


def _resampled(values: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """``reps`` bootstrap resamples of one configuration's runs, (reps, n): runs drawn with replacement."""
    return values[rng.integers(0, values.size, size=(reps, values.size))]


def _percentile_interval(estimates: np.ndarray) -> tuple[float, float]:
    """The percentile bootstrap interval (rliable's default method)."""
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.nanpercentile(estimates, [tail, 100 - tail])
    return float(low), float(high)


def _iqm_rows(samples: np.ndarray) -> np.ndarray:
    """The IQM of each row (rliable's aggregate_iqm: the 25 % trimmed mean)."""
    return stats.trim_mean(samples, 0.25, axis=1)


def _improvement_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) of each pair of rows: the Mann-Whitney U statistic over all pairs of runs, ties half, / (n m)."""
    greater = (x[:, :, None] > y[:, None, :]).mean(axis=(1, 2))
    return greater + 0.5 * (x[:, :, None] == y[:, None, :]).mean(axis=(1, 2))


# The bootstraps below are rliable's (stratified over tasks, percentile intervals; with one task, runs are
# resampled with replacement) computed for all resamples at once: rliable's loop calls scipy once per resample,
# minutes for a benchmark's tables. The point estimates are rliable's own functions.
def iqm(values: Sequence[float], reps: int = REPS, seed: int = BOOTSTRAP_SEED) -> dict[str, float]:
    """The IQM of one configuration's runs and its 95 % stratified-bootstrap interval."""
    scores = _scores(values)
    rng = np.random.default_rng(seed)
    low, high = _percentile_interval(_iqm_rows(_resampled(scores[:, 0], reps, rng)))
    return {"iqm": float(metrics.aggregate_iqm(scores)), "iqm_ci_low": low, "iqm_ci_high": high}


def improvement_probability(x: Sequence[float], y: Sequence[float], reps: int = REPS,
                            seed: int = BOOTSTRAP_SEED) -> dict[str, float]:
    """P(a run of X scores higher than a run of Y), with its 95 % bootstrap interval (X's and Y's runs resampled
    independently)."""
    scores_x, scores_y = _scores(x), _scores(y)
    rng = np.random.default_rng(seed)
    estimates = _improvement_rows(_resampled(scores_x[:, 0], reps, rng), _resampled(scores_y[:, 0], reps, rng))
    low, high = _percentile_interval(estimates)
    return {"p": float(metrics.probability_of_improvement(scores_x, scores_y)), "p_ci_low": low, "p_ci_high": high}


def iqm_ratio(x: Sequence[float], y: Sequence[float], reps: int = REPS, seed: int = BOOTSTRAP_SEED) -> dict[str, float]:
    """IQM(X) / IQM(Y) (X's share of Y, e.g. of the upper bound) with its 95 % stratified-bootstrap interval:
    the runs of X and of Y are resampled independently. NaN where Y's IQM is not above zero (no share)."""
    scores_x, scores_y = _scores(x), _scores(y)
    below = metrics.aggregate_iqm(scores_y)
    if below <= 0.0:
        return {"ratio": float("nan"), "ratio_ci_low": float("nan"), "ratio_ci_high": float("nan")}
    rng = np.random.default_rng(seed)
    above, under = _iqm_rows(_resampled(scores_x[:, 0], reps, rng)), _iqm_rows(_resampled(scores_y[:, 0], reps, rng))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.where(under > 0.0, above / np.where(under > 0.0, under, 1.0), np.nan)
    low, high = _percentile_interval(ratios)
    return {"ratio": float(metrics.aggregate_iqm(scores_x) / below), "ratio_ci_low": low, "ratio_ci_high": high}


def performance_profiles(groups: Mapping[str, Sequence[float]], taus: np.ndarray, reps: int = 2_000,
                         seed: int = BOOTSTRAP_SEED) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Fraction of each group's runs scoring above each tau, and its 95 % bootstrap band [2, len(taus)]."""
    with _SeededGlobalRandom(seed):
        profiles, bands = rly.create_performance_profile({k: _scores(v) for k, v in groups.items()}, taus, reps=reps,
                                                         confidence_interval_size=CONFIDENCE)
    return {k: np.asarray(v) for k, v in profiles.items()}, {k: np.asarray(v) for k, v in bands.items()}


def suptitle(figure: Figure, title: str) -> Text:
    """The figure's title, broken into lines that fit its width (a long title on one narrow panel is cut off)."""
    per_inch = 9  # characters per inch, about, at matplotlib's default suptitle size
    return figure.suptitle(textwrap.fill(title, width=max(20, int(figure.get_figwidth() * per_inch))))


def plot_intervals(panels: Mapping[str, Sequence[Mapping[str, float]]], path: str | Path, title: str) -> Path:
    """One panel per key (an engine), one row per entry: IQM (dot) with its 95 % interval (bar) and the mean
    (cross). Entries are dicts with ``label``, ``iqm``, ``iqm_ci_low``, ``iqm_ci_high``, ``mean`` and optionally
    ``color`` (a row's colour; default tab:blue)."""
    figure = Figure(figsize=(4.2 * max(1, len(panels)), 1.6 + 0.45 * max(len(v) for v in panels.values())))
    axes = figure.subplots(1, len(panels), squeeze=False)[0]
    for ax, (panel, rows) in zip(axes, panels.items()):
        y = np.arange(len(rows))[::-1]
        for yi, row in zip(y, rows):
            color = row.get("color") or "tab:blue"
            ax.plot([row["iqm_ci_low"], row["iqm_ci_high"]], [yi, yi], color=color, linewidth=4, alpha=0.5)
            ax.plot(row["iqm"], yi, "o", color=color)
            ax.plot(row["mean"], yi, "x", color="black")
        ax.set_yticks(y, [row["label"] for row in rows])
        ax.set_title(panel)
        ax.set_xlabel("return (IQM, 95 % CI; x = mean)")
        ax.grid(axis="x", alpha=0.3)
    suptitle(figure, title)
    figure.tight_layout()
    return atomic_write(path, lambda tmp: figure.savefig(tmp, format="png", dpi=120))


def plot_profiles(panels: Mapping[str, Mapping[str, Sequence[float]]], path: str | Path, title: str,
                  colors: Mapping[str, str] | None = None) -> Path:
    """One panel per key (an engine): each group's performance profile with its bootstrap band (``colors``: a
    group's colour in every panel)."""
    figure = Figure(figsize=(4.6 * max(1, len(panels)), 3.6))
    axes = figure.subplots(1, len(panels), squeeze=False)[0]
    for ax, (panel, groups) in zip(axes, panels.items()):
        top = max(max(v) for v in groups.values())
        taus = np.linspace(0.0, max(top, 1.0) * 1.05, 101)
        profiles, bands = performance_profiles(groups, taus)
        for name, profile in profiles.items():
            line, = ax.plot(taus, profile, label=name, color=(colors or {}).get(name))
            ax.fill_between(taus, bands[name][0], bands[name][1], color=line.get_color(), alpha=0.15)
        ax.set_title(panel)
        ax.set_xlabel("return threshold tau")
        ax.set_ylabel("fraction of runs with return > tau")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    suptitle(figure, title)
    figure.tight_layout()
    return atomic_write(path, lambda tmp: figure.savefig(tmp, format="png", dpi=120))
