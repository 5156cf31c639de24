"""rliable's statistics as the kit uses them: IQM with stratified-bootstrap intervals, probability of
improvement, performance profiles."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from rliable import library as rly
from rliable import metrics

from dr_bench.experiments.statistics import improvement_probability, iqm, iqm_ratio, performance_profiles, suptitle


def test_iqm_is_the_mean_of_the_middle_half():
    values = [900.0, 1000.0, 1200.0, 2800.0, 3000.0, 5000.0, 100.0, 2000.0]
    middle = sorted(values)[2:6]
    assert iqm(values, reps=200)["iqm"] == pytest.approx(np.mean(middle))


@settings(max_examples=20, deadline=None)
@given(st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=2, max_size=8))
def test_iqm_interval_brackets_the_point_and_is_reproducible(values):
    first, second = iqm(values, reps=300), iqm(values, reps=300)
    assert first == second
    assert first["iqm_ci_low"] - 1e-9 <= first["iqm"] <= first["iqm_ci_high"] + 1e-9
    assert min(values) - 1e-9 <= first["iqm_ci_low"] and first["iqm_ci_high"] <= max(values) + 1e-9


def test_probability_of_improvement():
    assert improvement_probability([2000, 2500, 3000], [900, 1000, 1100], reps=300)["p"] == 1.0
    same = improvement_probability([1, 2, 3], [1, 2, 3], reps=300)
    assert same["p"] == 0.5 and same["p_ci_low"] < 0.5 < same["p_ci_high"]
    assert improvement_probability([1, 2], [3, 4], reps=300)["p"] == 0.0


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(100, 4000), min_size=3, max_size=8), st.lists(st.floats(100, 4000), min_size=3, max_size=8))
def test_share_of_the_upper_bound_is_the_ratio_of_iqms_with_a_bracketing_interval(x, y):
    share = iqm_ratio(x, y, reps=300)
    assert share["ratio"] == pytest.approx(iqm(x, reps=10)["iqm"] / iqm(y, reps=10)["iqm"])
    assert share["ratio_ci_low"] - 1e-9 <= share["ratio"] <= share["ratio_ci_high"] + 1e-9
    assert share["ratio_ci_low"] >= min(x) / max(y) - 1e-9 and share["ratio_ci_high"] <= max(x) / min(y) + 1e-9
    assert iqm_ratio(x, y, reps=300) == share  # seeded


def test_no_share_of_a_bound_that_scores_nothing():
    assert all(math.isnan(v) for v in iqm_ratio([1.0, 2.0], [0.0, 0.0], reps=100).values())


def test_performance_profile_counts_runs_above_each_threshold():
    profiles, bands = performance_profiles({"a": [1.0, 2.0, 3.0]}, np.array([0.0, 1.5, 2.5, 3.5]), reps=100)
    np.testing.assert_allclose(profiles["a"], [1.0, 2 / 3, 1 / 3, 0.0])
    assert bands["a"].shape == (2, 4)


@pytest.mark.parametrize("bad", [[], [1.0, math.nan], [math.inf]])
def test_scores_must_be_finite(bad):
    with pytest.raises(ValueError, match="finite"):
        iqm(bad)


def test_the_vectorized_bootstraps_give_rliables_intervals():
    """The kit's bootstraps resample as rliable's do (runs with replacement, percentile intervals): on the same
    scores their interval ends agree within the resampling error of the two independent draws."""
    rng = np.random.default_rng(3)
    x, y = rng.normal(1000, 300, 10), rng.normal(1200, 200, 8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        _, iqm_ref = rly.get_interval_estimates({"x": x.reshape(-1, 1)}, lambda s: np.array([metrics.aggregate_iqm(s)]),
                                                reps=4000, random_state=np.random.RandomState(0))
        _, poi_ref = rly.get_interval_estimates({"xy": (x.reshape(-1, 1), y.reshape(-1, 1))},
                                                metrics.probability_of_improvement, reps=4000,
                                                random_state=np.random.RandomState(0))
    mine = iqm(x, reps=4000)
    assert (mine["iqm_ci_low"], mine["iqm_ci_high"]) == pytest.approx(tuple(iqm_ref["x"][:, 0]), rel=0.03)
    poi = improvement_probability(x, y, reps=4000)
    assert (poi["p_ci_low"], poi["p_ci_high"]) == pytest.approx(tuple(np.ravel(poi_ref["xy"])), abs=0.04)
    assert poi["p"] == pytest.approx(metrics.probability_of_improvement(x.reshape(-1, 1), y.reshape(-1, 1)))


@settings(max_examples=15, deadline=None)
@given(width=st.floats(3.0, 12.0), words=st.lists(st.sampled_from(["the", "evaluations", "return", "20 %", "of",
                                                                   "training", "domain", "PPO:"]), max_size=40))
def test_a_figure_title_is_broken_into_lines_that_fit_the_figure(width, words):
    figure = Figure(figsize=(width, 3.0))
    canvas = FigureCanvasAgg(figure)
    title = suptitle(figure, " ".join(words))
    canvas.draw()
    extent = title.get_window_extent(canvas.get_renderer())
    assert 0 <= extent.x0 and extent.x1 <= figure.bbox.width
