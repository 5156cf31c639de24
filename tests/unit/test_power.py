"""lambda, the oracle's paired test and its power (:mod:`dr_bench.diagnosis.power`), the detection limits'
line search (:mod:`dr_bench.diagnosis.limits`) and the line the command prints: synthetic rows, no simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dr_bench.cli.diagnose import limits_line
from dr_bench.diagnosis.limits import smallest_change
from dr_bench.diagnosis.power import PairedLine, line_lambda, oracle_power, paired_lambda, report_alpha
from dr_bench.diagnosis.scoring import detection_se


def _rows(n: int = 600, episodes: int = 20, noise: float = 0.1, seed: int = 0):
    rng = np.random.default_rng(seed)
    groups = np.repeat(np.arange(episodes), n // episodes)
    blocks = groups * 3 + np.tile(np.repeat(np.arange(3), n // episodes // 3 + 1)[: n // episodes], episodes)
    change = rng.normal(size=(n, 11)) * (1 + 0.3 * rng.normal(size=(episodes, 1)))[groups]
    return change, noise * rng.normal(size=(n, 11)), groups, blocks


def test_oracle_power_is_phi_of_sqrt_lambda_less_z():
    alpha = report_alpha(3.0)
    assert alpha == pytest.approx(0.0013499, rel=1e-4)
    assert oracle_power(9.0, alpha) == pytest.approx(0.5, abs=1e-12)  # sqrt(9) = z: half the time
    assert oracle_power(10.0, 0.005) == pytest.approx(0.72, abs=0.005)  # the 1 % two-sided level
    assert oracle_power(30.0, 0.005) == pytest.approx(0.998, abs=0.001)
    assert oracle_power(0.0, alpha) == pytest.approx(alpha)


def test_lambda_is_the_squared_expected_t_of_the_paired_test_with_the_diagnosis_se():
    change, noise, groups, blocks = _rows()
    d = (change**2).sum(axis=1) + 2 * (change * noise).sum(axis=1)  # |r_M|^2 - |r_T|^2, r_M = r_T + D
    se = detection_se(d[:, None], groups, blocks)
    expected = ((change**2).sum(axis=1).mean() / se) ** 2
    line = PairedLine.of(change, noise, groups, blocks)
    assert line.lam(1.0) == pytest.approx(expected, rel=1e-12)
    target = np.zeros_like(change)  # the rows' targets: T predicts target + noise, M target + noise + D
    assert paired_lambda(noise + change, noise, target, np.ones(11), groups, blocks, np.inf) == pytest.approx(expected)
    for s in (-0.3, 0.01, 2.0):  # the closed form along the line is the direct computation at s D
        direct = PairedLine.of(s * change, noise, groups, blocks).lam(1.0)
        assert line.lam(s) == pytest.approx(direct, rel=1e-9)


def test_lambda_grows_as_the_square_of_a_small_change_and_levels_off():
    change, noise, groups, blocks = _rows(noise=1.0)
    line = PairedLine.of(change, noise, groups, blocks)
    small = [line.lam(s) for s in (1e-4, 2e-4)]
    assert small[1] / small[0] == pytest.approx(4.0, rel=1e-3)
    clean = PairedLine.of(change, np.zeros_like(noise), groups, blocks)  # no noise: the change's own spread
    assert clean.lam(1e-6) == pytest.approx(clean.lam(10.0), rel=1e-9)
    assert line.lam(1e3) == pytest.approx(clean.lam(1.0), rel=1e-3)


def test_the_smallest_change_reaches_the_target_on_each_side():
    change, noise, groups, blocks = _rows(noise=1.0)
    lines = [PairedLine.of(change, noise, groups, blocks)]
    up, down = smallest_change(lines, 10.0, 5.0), smallest_change(lines, 10.0, -5.0)
    assert 0 < up < 5 and -5 < down < 0
    assert line_lambda(lines, up) == pytest.approx(10.0, rel=1e-6)
    assert line_lambda(lines, down) == pytest.approx(10.0, rel=1e-6)
    assert line_lambda(lines, 0.9 * up) < 10.0
    assert up == pytest.approx(math.sqrt(10.0 / line_lambda(lines, 1e-3)) * 1e-3, rel=0.05)  # noise-limited
    assert smallest_change(lines, 10.0, 1e-3) is None  # the bound comes first
    assert smallest_change(lines, 1e9, 5.0) is None  # beyond what the change's spread allows


def test_the_command_names_the_three_largest_limits_against_their_values():
    def limit(unit, reference, change):
        return {"parameter": "x", "unit": unit, "reference": reference, "change": change,
                "lambda_at_change": [10.0, 10.0], "replayed": [False, True]}

    report = {"detection_limits": {
        "torso_mass": limit("kg", 3.5, [-0.47, 0.71]), "leg_mass": limit("kg", 2.7, [-0.69, 1.66]),
        "joint_damping": limit("N m s/rad", 1.0, [None, 2.16]), "joint_armature": limit("kg m^2", 1.0, [-0.055, 0.066]),
        "ground_friction": limit("factor", 1.0, [-0.0035, 0.0039]),
        "action_delay": limit("control steps", 0.0, [None, 1.0])}}  # one step shows: nothing to say
    assert limits_line(report) == (
        "these data would not show: a joint_damping decrease of any size or increase below 2.2 N m s/rad, "
        "a leg_mass change within -0.69/+1.7 kg, a torso_mass change within -0.47/+0.71 kg")
    assert limits_line({"detection_limits": {"action_delay": limit("control steps", 0.0, [None, 1.0])}}) is None
    assert limits_line({}) is None  # a report from before the limits
