"""The diagnosis' paired comparisons leave out the rows where the baseline errs far beyond its median
(PyBullet's inexact contact replay): the rule, and that it gives a true improvement its power back."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dr_bench.diagnosis.multistep import MultiStep, improves, paired_gain
from dr_bench.diagnosis.scoring import ordinary_rows, paired_rows


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1e3, allow_nan=False), min_size=1, max_size=200), st.floats(1.0, 100.0))
def test_ordinary_rows_are_those_within_the_cut(values, cut):
    errors = np.array(values)
    keep = ordinary_rows(errors, cut)
    median = np.median(errors)
    if median > 0:
        np.testing.assert_array_equal(keep, errors <= cut * median)
        assert keep.any()  # the median row itself is always kept
    else:
        assert keep.all()
    assert ordinary_rows(errors, np.inf).all()


def _points(errors: np.ndarray, groups: np.ndarray) -> list[MultiStep]:
    return [MultiStep(8, float(errors.mean()), 0.0, 0.0, len(errors), errors, groups)]


def test_a_few_replay_outliers_no_longer_hide_a_true_improvement():
    rng = np.random.default_rng(0)
    n = 600
    groups = np.repeat(np.arange(30), n // 30)
    noise = rng.chisquare(11, n) / 11
    before = noise + 0.2  # the simulator as given errs by 0.2 on every start
    after = noise.copy()  # the cause removes it
    # five starts where the replay itself goes wrong (contact), by a different amount for each model
    bad = rng.choice(n, 5, replace=False)
    before[bad] += rng.uniform(50, 200, 5)
    after[bad] += rng.uniform(50, 200, 5)
    gain, se = paired_gain(_points(before, groups), _points(after, groups))
    assert not gain > 3 * se  # with every start the outliers swamp the gain ...
    assert not improves(_points(before, groups), _points(after, groups), 3.0)
    trimmed_gain, trimmed_se = paired_gain(_points(before, groups), _points(after, groups), 20.0)
    assert abs(trimmed_gain - 0.2) < 1e-9  # ... without them it is exactly the 0.2 the cause removes
    assert improves(_points(before, groups), _points(after, groups), 3.0, 20.0)


def test_leaving_out_rows_does_not_invent_an_improvement():
    rng = np.random.default_rng(1)
    n = 600
    groups = np.repeat(np.arange(30), n // 30)
    found = 0
    for _ in range(200):
        before = rng.standard_t(2, n) ** 2  # heavy-tailed, and the two models equally good
        after = rng.standard_t(2, n) ** 2
        found += improves(_points(before, groups), _points(after, groups), 3.0, 20.0)
    assert found <= 4  # a 3-SE test: about 0.1 % false positives, 2 % allowed here


def test_rows_where_the_effect_itself_errs_most_are_kept():
    # the simulator as given errs most where the effect acts (a heavier leg in its fastest swings): those
    # rows are the evidence, and the comparison keeps them
    rng = np.random.default_rng(2)
    n = 600
    groups = np.repeat(np.arange(30), n // 30)
    noise = rng.chisquare(11, n) / 11
    effect = np.where(rng.random(n) < 0.03, 40.0, 0.0)  # 3 % of the rows, far beyond 20x the median
    before, after = noise + effect + rng.normal(0, 0.05, n), noise + rng.normal(0, 0.05, n)
    assert not ordinary_rows(before, 20.0).all()
    assert paired_rows(before, after, groups, 20.0).all()
    gain, se = paired_gain(_points(before, groups), _points(after, groups), 20.0)
    assert gain == pytest.approx(effect.mean(), rel=0.05) and gain > 3 * se
