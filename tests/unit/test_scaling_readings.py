"""Readings of a fitted set up to the common scaling of the masses, damping, armature and gain."""

import math
import warnings

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dr_bench.diagnosis.scaling import (SCALE_INVARIANT, partial_readings, scale_equivalent, scaled_stand_in,
                                        smaller_readings)
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import TARGET

LIBRARY = tuple(EFFECTS)


def nominal(name: str) -> float:
    return EFFECTS[name].value_in(TARGET)


def test_a_set_whose_unseen_members_moved_with_a_cluster_has_the_smaller_set_among_its_readings():
    # a torso mass, the armature and the gain x1.18 (suite case 90) is every other mass, the damping and the
    # armature x1/1.18; fitted with the leg and the damping unseen, it is torso, thigh, foot and armature
    k = math.log(1.18)
    truth = {"torso_mass": nominal("torso_mass") * 0.82, "joint_armature": 0.42, "actuator_gain": nominal("actuator_gain") * 1.18}
    fitted = {"torso_mass": truth["torso_mass"] * math.exp(-k), "thigh_mass": nominal("thigh_mass") * math.exp(-k),
              "foot_mass": nominal("foot_mass") * math.exp(-k), "joint_armature": truth["joint_armature"] * math.exp(-k)}
    readings = partial_readings(fitted, TARGET, LIBRARY)
    match = next(r for r in readings if set(r) == set(truth))
    for name, value in truth.items():
        assert math.isclose(match[name], value, rel_tol=1e-9)


def test_a_set_with_no_shared_factor_has_no_smaller_reading():
    fitted = {"torso_mass": nominal("torso_mass") * 1.3, "thigh_mass": nominal("thigh_mass") * 0.8}
    assert partial_readings(fitted, TARGET, LIBRARY) == []
    assert smaller_readings(fitted, None, TARGET, LIBRARY) == []


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(SCALE_INVARIANT), st.floats(-0.7, 0.7), min_size=1, max_size=6),
       st.sets(st.sampled_from(SCALE_INVARIANT)))
def test_every_reading_is_smaller_and_in_the_library(logs, excluded):
    values = {n: nominal(n) * math.exp(f) for n, f in logs.items() if nominal(n) > 0}
    values["observation_noise"] = 0.01
    library = [n for n in LIBRARY if n not in excluded or n in values]
    for reading in smaller_readings(values, None, TARGET, library):
        assert len(reading) < len(values) and set(reading) <= set(library)
        assert reading["observation_noise"] == 0.01  # effects outside the scaling are kept as fitted
        assert all(v > 0 and math.isfinite(v) for v in reading.values())
        assert all(EFFECTS[n].bounds[0] <= v <= EFFECTS[n].bounds[1] for n, v in reading.items())


def test_a_reading_that_needs_a_value_outside_its_bounds_is_left_out():
    # two masses at a quarter and the armature x2.2: their cluster's factor 1/4 would carry the foot to 4 x 5.09 kg,
    # past the library's 15 kg; the diagnosis must not try to make that domain (it was refused before)
    fitted = {"leg_mass": nominal("leg_mass") / 4, "thigh_mass": nominal("thigh_mass") / 4, "joint_armature": 2.23}
    partial = partial_readings(fitted, TARGET, LIBRARY)
    assert any(r.get("foot_mass", 0.0) > EFFECTS["foot_mass"].bounds[1] for r in partial)
    readings = smaller_readings(fitted, None, TARGET, LIBRARY)
    assert readings and not any("foot_mass" in r for r in readings)
    assert all(EFFECTS[n].bounds[0] <= v <= EFFECTS[n].bounds[1] for r in readings for n, v in r.items())


def test_a_member_fitted_at_zero_shares_no_factor_and_raises_no_warning():
    doubled = {n: 2.0 * getattr(TARGET, n) for n in ("torso_mass", "thigh_mass", "leg_mass", "foot_mass")}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # log(0) and the mean of an empty cluster warned before
        assert scale_equivalent({**doubled, "joint_damping": 0.0, "joint_armature": 2.0 * TARGET.joint_armature},
                                TARGET) is None
        reading = scaled_stand_in({**doubled, "joint_damping": 0.0}, TARGET)
        readings = partial_readings({**doubled, "joint_damping": 0.0}, TARGET, ["actuator_gain"])
    # the four masses share x2: read as the armature and the gain halved; the damping stays at zero
    assert reading is not None and reading["joint_damping"] == 0.0
    assert reading["joint_armature"] == pytest.approx(TARGET.joint_armature / 2)
    assert all(r.get("joint_damping", 0.0) == 0.0 for r in readings)
