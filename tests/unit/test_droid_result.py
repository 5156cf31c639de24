"""Which of DROID's iterates is its result: the last, the mean of the last ones, or the lowest distance among
both (on a distance with a known minimum, no engine)."""

import numpy as np
import pytest

from dr_bench.calibration.optimizers import droid
from dr_bench.calibration_settings import CalibrationSettings
from dr_bench.domain.parameters import resolve_domain

TRUTH = 3.5


def _objective(candidates):
    return np.array([abs(c.torso_mass - TRUTH) for c in candidates])  # |x - 3.5|: gradient +-1


@pytest.mark.parametrize("lr, result, expected", [
    # a step of 0.4 from 2.53 reaches 3.33, then oscillates 3.73 / 3.33: the last is off, the mean of the
    # last iterates close to the truth, and "best" takes that mean (its distance is the lowest)
    (0.4, "last", None), (0.4, "average", 3.53), (0.4, "best", 3.53),
])
def test_droid_result_picks_its_point(lr, result, expected):
    settings = CalibrationSettings(iterations=12, lr=lr, step=0.01, result=result, average_iterates=4)
    theta, history, trace, final = droid(_objective, ["torso_mass"], resolve_domain("source"), settings, progress=False)
    assert len(history) == len(trace)
    if result == "last":
        assert theta[0] == trace[-1][0] and final == history[-1]
    else:
        assert theta[0] == pytest.approx(expected, abs=0.02)
        assert final == pytest.approx(abs(theta[0] - TRUTH))
    if result == "best":
        assert final == min(history)


def test_best_keeps_a_descent_that_is_still_on_its_way():
    settings = CalibrationSettings(iterations=5, lr=0.1, step=0.01, result="best", average_iterates=5)
    theta, history, _, final = droid(_objective, ["torso_mass"], resolve_domain("source"), settings, progress=False)
    assert final == min(history) and theta[0] == pytest.approx(resolve_domain("source").torso_mass + 0.5)


def test_an_unknown_result_is_refused():
    with pytest.raises(ValueError, match="result must be one of best, last, average"):
        CalibrationSettings(result="median")
