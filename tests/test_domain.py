"""Domain parameters: presets, overrides by name, refusal of bad values."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dr_bench.domain.parameters import MAX_ACTION_DELAY, PRESETS, SOURCE, TARGET, DomainParameters, resolve_domain


def test_presets_are_the_seed_reports():
    assert (TARGET.torso_mass, TARGET.thigh_mass, TARGET.leg_mass, TARGET.foot_mass) == (
        3.53429174, 3.92699082, 2.71433605, 5.0893801,
    )
    assert (TARGET.joint_damping, TARGET.joint_armature, TARGET.actuator_gain, TARGET.ground_friction) == (1, 1, 1, 1)
    assert SOURCE.torso_mass == pytest.approx(TARGET.torso_mass - 1.0)
    assert SOURCE.replace(torso_mass=TARGET.torso_mass) == TARGET
    assert TARGET.to_physical().gear == 200.0
    assert set(PRESETS) == {"source", "target"}


def test_resolve_forms():
    assert resolve_domain("source") is SOURCE
    assert resolve_domain(None) is TARGET
    assert resolve_domain({"torso_mass": 3.0}).torso_mass == 3.0
    assert resolve_domain({"preset": "source", "foot_mass": 6}).torso_mass == SOURCE.torso_mass
    assert resolve_domain({"foot_mass": 6}, base=SOURCE).torso_mass == SOURCE.torso_mass


@pytest.mark.parametrize(
    "domain, message",
    [
        ("moon", r"unknown domain 'moon'; presets: target, source"),
        ({"head_mass": 1.0}, r"unknown domain parameter 'head_mass'; valid parameters: torso_mass"),
        ({"torso_mass": -1.0}, r"torso_mass must be a positive mass in kg, got -1.0"),
        ({"torso_mass": 0.0}, r"torso_mass must be a positive mass"),
        ({"foot_mass": float("nan")}, r"foot_mass must be finite, got nan"),
        ({"joint_damping": float("inf")}, r"joint_damping must be finite"),
        ({"joint_armature": -0.1}, r"joint_armature must be >= 0"),
        ({"actuator_gain": 0.0}, r"actuator_gain must be > 0"),
        ({"ground_friction": "slippery"}, r"ground_friction must be a number, got 'slippery'"),
        (42, r"a domain is a preset name"),
    ],
)
def test_bad_domains_are_refused(domain, message):
    with pytest.raises(ValueError, match=message):
        resolve_domain(domain)


@given(st.sampled_from(DomainParameters.names()), st.floats(allow_nan=True, allow_infinity=True))
def test_any_value_is_accepted_or_refused_clearly(name, value):
    """Whatever float comes in, the result is valid parameters or a ValueError naming the parameter."""
    try:
        params = TARGET.replace(**{name: value})
    except ValueError as exc:
        assert name in str(exc)
        finite_positive = math.isfinite(value) and value > 0
        delay_refused = name == "action_delay" and finite_positive and (value != int(value) or value > MAX_ACTION_DELAY)
        assert not finite_positive or delay_refused
    else:
        assert getattr(params, name) == value
        assert math.isfinite(value) and value >= 0
