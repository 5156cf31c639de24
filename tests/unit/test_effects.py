"""The effect library: names, parsing, and on both engines each effect moves the dynamics the
way physics says it should."""

from __future__ import annotations

import numpy as np
import pytest

from backends.registry import make_backend
from dr_bench.domain.parameters import PARAMETERS, TARGET
from dr_bench.domain.effects import EFFECTS, apply_effects, get_effect, normalize_effects, parse_effect
from dr_bench.envs.hopper import INIT_QPOS, state_to_observation

NAMES = ("torso_mass", "thigh_mass", "leg_mass", "foot_mass", "joint_damping", "joint_armature", "actuator_gain",
         "ground_friction", "action_delay", "observation_noise")


def test_library_names_are_the_parameters_names():
    assert tuple(EFFECTS) == NAMES
    assert all(EFFECTS[n].name == n == EFFECTS[n].parameter.name for n in NAMES)
    assert EFFECTS["action_delay"].integer and not EFFECTS["action_delay"].physical
    assert not EFFECTS["observation_noise"].physical


def test_parse_and_normalize():
    assert parse_effect("joint_armature=2.0") == ("joint_armature", 2.0)
    assert parse_effect("action_delay=2") == ("action_delay", 2)
    assert normalize_effects({"torso_mass": 3.0}) == {"torso_mass": 3.0}
    assert normalize_effects(["actuator_gain=0.8"]) == {"actuator_gain": 0.8}
    domain = apply_effects(TARGET, ["torso_mass=4", "action_delay=2", "observation_noise=0.01"])
    assert (domain.torso_mass, domain.action_delay, domain.observation_noise) == (4.0, 2, 0.01)


@pytest.mark.parametrize("text", ["bogus=1", "joint_armature", "joint_armature=abc", "action_delay=1.5",
                                  "torso_mass=-1", "armature=1", "torso_mass.mass=1", "actuator_gain=nan"])
def test_bad_effects_are_refused(text):
    with pytest.raises(ValueError):
        parse_effect(text)


@pytest.mark.parametrize("effects", [{"torso_mass": {"mass": 3.0}}, {"armature": 1.0}, {"torso_mass": "3"}])
def test_an_effect_value_is_a_plain_number_under_its_parameters_name(effects):
    with pytest.raises(ValueError):
        normalize_effects(effects)


def test_an_effect_takes_its_unit_and_kind_from_the_parameter_table():
    for effect in EFFECTS.values():
        parameter = PARAMETERS[effect.name]
        assert effect.parameter is parameter and effect.unit == parameter.unit
        assert effect.integer == parameter.integer and effect.physical == (parameter.applied_by == "engine")
    with pytest.raises(ValueError, match=r"^effect joint_armature must be in \[0.0, 10.0\] kg m\^2, got 11.0$"):
        parse_effect("joint_armature=11")
    with pytest.raises(ValueError, match=r"^effect torso_mass must be in \[0.3, 15.0\] kg, got 1e\+308$"):
        parse_effect("torso_mass=1e308")


def test_unknown_effect_lists_the_library():
    with pytest.raises(ValueError, match="torso_mass"):
        get_effect("tors_mass")


def _run(backend: str, effects, qpos, ctrl, steps, qvel=None):
    sim = make_backend(backend)
    try:
        sim.set_parameters(apply_effects(TARGET, effects).to_physical())
        sim.set_state(qpos, np.zeros(6) if qvel is None else qvel)
        states = []
        for _ in range(steps):
            sim.step(np.asarray(ctrl, dtype=float), 4)
            states.append(np.concatenate(sim.get_state()))
        return np.array(states)
    finally:
        sim.close()


def test_heavier_torso_sinks_lower_after_a_drop(backend):
    start = INIT_QPOS.copy()
    start[1] = 1.6
    nominal = _run(backend, None, start, [0, 0, 0], 80)[:, 1].min()
    heavy = _run(backend, ["torso_mass=6.0"], start, [0, 0, 0], 80)[:, 1].min()
    assert heavy < nominal


# In flight (torso at 3 m), a torque away from the joint limit; the joint's speed after three control
# steps: a heavier link, more damping or more armature is slower, more gain faster.
FLIGHT_CASES = [
    ("thigh_mass=8", 3, [-1, 0, 0], "slower"),
    ("leg_mass=6", 4, [0, -1, 0], "slower"),
    ("foot_mass=10", 5, [0, 0, 1], "slower"),
    ("joint_damping=10", 3, [-1, 0, 0], "slower"),
    ("joint_damping=10", 5, [0, 0, 1], "slower"),
    ("joint_armature=3", 3, [-1, 0, 0], "slower"),
    ("actuator_gain=2", 3, [-1, 0, 0], "faster"),
]


@pytest.mark.parametrize("effect,joint,ctrl,direction", FLIGHT_CASES, ids=[c[0] + f"-j{c[1]}" for c in FLIGHT_CASES])
def test_joint_effects_in_flight(backend, effect, joint, ctrl, direction):
    start = INIT_QPOS.copy()
    start[1] = 3.0
    nominal = abs(_run(backend, None, start, ctrl, 3)[-1, 6 + joint])
    changed = abs(_run(backend, [effect], start, ctrl, 3)[-1, 6 + joint])
    assert (changed < 0.99 * nominal) if direction == "slower" else (changed > 1.5 * nominal)


def test_ground_friction_acts_only_through_contact(backend):
    flight = INIT_QPOS.copy()
    flight[1] = 3.0
    a = _run(backend, None, flight, [0.5, -0.5, 0.5], 5)
    b = _run(backend, ["ground_friction=0.05"], flight, [0.5, -0.5, 0.5], 5)
    np.testing.assert_allclose(a, b, atol=1e-12)
    # Foot planted, body moving forward at 1 m/s: the foot's grip carries the body over it; with less
    # grip the foot slips and the torso travels less (monotone in the friction factor on both engines).
    stance = INIT_QPOS.copy()
    stance[1] = 1.2
    qvel = np.zeros(6)
    qvel[0] = 1.0
    travel = [_run(backend, [f"ground_friction={f}"], stance, [0, 0, 0], 5, qvel)[-1, 0] for f in (0.05, 0.3, 1.0)]
    assert travel[0] < travel[1] < travel[2]


def test_action_delay_postpones_the_first_response(make_env):
    plain, delayed = make_env(), make_env(effects=["action_delay=2"])
    zero = make_env()
    for env in (plain, delayed, zero):
        env.reset(seed=3)
    action = np.array([-1.0, -1.0, 1.0])
    for k in range(4):
        o_plain = plain.step(action)[0]
        o_delayed = delayed.step(action)[0]
        o_zero = zero.step(np.zeros(3))[0]
        if k < 2:  # the motors still apply the zeros that fill the delay queue
            np.testing.assert_allclose(o_delayed, o_zero, atol=1e-12)
            assert np.abs(o_plain - o_zero).max() > 1e-3
        else:
            assert np.abs(o_delayed - o_zero).max() > 1e-3


def test_observation_noise_leaves_the_state_alone(make_env):
    env = make_env(effects=["observation_noise=0.05"])
    obs, _ = env.reset(seed=0)
    diffs = [obs - state_to_observation(*env.unwrapped.state())]
    for _ in range(30):
        obs, *_ = env.step(np.zeros(3))
        diffs.append(obs - state_to_observation(*env.unwrapped.state()))
    diffs = np.concatenate(diffs)
    assert 0.035 < diffs.std() < 0.065
    clean = make_env()
    clean.reset(seed=0)
    qpos, qvel = clean.unwrapped.state()
    noisy_qpos, noisy_qvel = env.unwrapped.state()
    assert np.isfinite(noisy_qpos).all() and qpos.shape == noisy_qpos.shape
