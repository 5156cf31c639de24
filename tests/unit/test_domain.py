"""Domain parameters: the table, presets, overrides by name, refusal of bad values (in the domain, its effects
and its randomizers alike)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dr_bench.domain.effects import EFFECTS, Effect, normalize_effects
from dr_bench.domain.parameters import (
    MASS_PARAMETERS,
    MAX_ACTION_DELAY,
    PARAMETERS,
    PRESETS,
    SOURCE,
    TARGET,
    DomainParameters,
    is_finite_number,
    resolve_domain,
)
from dr_bench.domain.randomization import UniformRandomizer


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
    parameter = PARAMETERS[name]
    try:
        params = TARGET.replace(**{name: value})
    except ValueError as exc:
        assert name in str(exc) and len(str(exc).splitlines()) == 1
        assert not (math.isfinite(value) and parameter.contains(value)) or (parameter.integer and value != int(value))
    else:
        assert getattr(params, name) == value
        assert math.isfinite(value) and parameter.bounds[0] <= value <= parameter.bounds[1]


# ------------------------------------------------------------------------------ the table
def test_the_table_gives_the_fields_presets_and_engine_split():
    assert tuple(PARAMETERS) == DomainParameters.names() == (
        "torso_mass", "thigh_mass", "leg_mass", "foot_mass", "joint_damping", "joint_armature", "ground_friction",
        "actuator_gain", "action_delay", "observation_noise")
    assert TARGET.as_dict() == {p.name: p.target for p in PARAMETERS.values()}
    assert SOURCE.as_dict() == {p.name: p.source for p in PARAMETERS.values()}
    assert DomainParameters.physical_names() == tuple(p.name for p in PARAMETERS.values() if p.applied_by == "engine")
    assert [p.name for p in PARAMETERS.values() if p.applied_by == "env"] == ["action_delay", "observation_noise"]
    assert MASS_PARAMETERS == {"torso_mass": "torso", "thigh_mass": "thigh", "leg_mass": "leg", "foot_mass": "foot"}
    assert MAX_ACTION_DELAY == 50 and [p.name for p in PARAMETERS.values() if p.integer] == ["action_delay"]
    for p in PARAMETERS.values():
        assert p.contains(p.target) and p.contains(p.source) and math.isfinite(p.bounds[1]) and p.doc and p.unit
    assert isinstance(TARGET.action_delay, int) and isinstance(TARGET.torso_mass, float)


def test_an_absurd_mass_is_refused_naming_its_bound():
    with pytest.raises(ValueError, match=r"^domain parameter torso_mass must be at most 100 kg, got 1e\+308$"):
        TARGET.replace(torso_mass=1e308)
    with pytest.raises(ValueError, match=r"torso_mass must be at most 100 kg"):
        DomainParameters(torso_mass=1e308)


_BOOLEANS = st.sampled_from([True, False, np.True_, np.False_])


@given(st.sampled_from(list(PARAMETERS)), _BOOLEANS)
def test_booleans_are_not_numbers_anywhere(name, flag):
    with pytest.raises(ValueError, match=f"{name} must be a number"):
        DomainParameters(**{name: flag})
    with pytest.raises(ValueError, match=f"{name} must be a number"):
        TARGET.replace(**{name: flag})
    with pytest.raises(ValueError, match=f"{name} must be a number"):
        resolve_domain({name: flag})
    for effect in (e for e in EFFECTS.values() if e.parameter.name == name):
        with pytest.raises(ValueError, match=f"effect {effect.name}.*must be a finite number"):
            effect.check(flag)
        with pytest.raises(ValueError, match=f"effect {effect.name}"):
            normalize_effects({effect.name: flag})
    with pytest.raises(ValueError, match=f"spread phi of {name} must be a number"):
        UniformRandomizer({name: flag})


_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                    st.sampled_from([1e308, -1e308, 10**400, 5e-324, 100.0, 100.0000001, 50, 51, 10.0, 10.5]))


@given(st.sampled_from(list(PARAMETERS)), _VALUES)
def test_every_parameter_s_bounds_hold_in_the_domain_and_its_effects(name, value):
    """DomainParameters accepts exactly the table's values; each effect accepts a subset of them; both
    refuse the rest with one line naming the parameter."""
    parameter = PARAMETERS[name]
    valid = is_finite_number(value) and parameter.contains(value) and (not parameter.integer or value == int(value))
    try:
        params = DomainParameters(**{name: value})
    except ValueError as exc:
        assert not valid and f"domain parameter {name} " in str(exc) and "\n" not in str(exc)
    else:
        assert valid and getattr(params, name) == value
    for effect in (e for e in EFFECTS.values() if e.parameter is parameter):
        try:
            domain = effect.apply(TARGET, value)
        except ValueError as exc:
            assert name in str(exc) and f"effect {effect.name}" in str(exc) and "\n" not in str(exc)
        else:
            assert valid and getattr(domain, name) == value


@given(st.sampled_from(list(PARAMETERS)), st.floats(0.0, 1.0, exclude_min=True, exclude_max=True),
       st.floats(0.0, 1.0))
def test_every_parameter_s_bounds_hold_in_the_randomizer(name, phi, where):
    """A randomizer is refused, naming the parameter, exactly when its range leaves the parameter's bounds;
    an accepted one draws valid domains."""
    parameter = PARAMETERS[name]
    low, high = parameter.bounds
    nominal = low + where * (high - low)
    if parameter.integer:
        nominal = round(nominal)
    if not parameter.contains(nominal):
        return
    base = TARGET.replace(**{name: nominal})
    spread = ((1 - phi) * getattr(base, name), (1 + phi) * getattr(base, name))
    try:
        randomizer = UniformRandomizer({name: phi}, base=base)
    except ValueError as exc:
        assert f"domain parameter {name} " in str(exc) and parameter.interval() in str(exc)
        assert not (parameter.contains(spread[0]) and parameter.contains(spread[1]))
    else:
        assert randomizer.bounds[name] == spread
        rng = np.random.default_rng(0)
        assert all(parameter.contains(getattr(randomizer.draw(rng), name)) for _ in range(5))


def test_an_effect_s_search_range_must_lie_within_its_parameter():
    for effect in EFFECTS.values():
        assert all(effect.parameter.contains(end) for end in effect.bounds)
    with pytest.raises(ValueError, match=r"effect torso_mass: its bounds .* leave the parameter's \(0, 100\] kg"):
        Effect(PARAMETERS["torso_mass"], (1.0, 500.0))


def test_the_command_line_s_scenario_names_are_the_scenarios():
    from dr_bench.domain.scenarios import SCENARIOS
    from dr_bench.names import SCENARIO_NAMES

    assert tuple(SCENARIOS) == SCENARIO_NAMES
