"""The engine seam: registry, model building, parameters read back from the engine, state."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from backends import mjcf
from backends.base import HOPPER_ASSET, PhysicalParameters
from backends.registry import backend_class, make_backend

INIT_QPOS = np.array([0.0, 1.25, 0.0, 0.0, 0.0, 0.0])
ZERO = np.zeros(6)


def test_unknown_backend_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown backend 'bullet'; valid backends: mujoco, pybullet"):
        backend_class("bullet")


def test_reader_matches_mujoco_compiler():
    """The asset reader computes the masses, centres of mass and inertias MuJoCo's compiler does."""
    model = mjcf.load(HOPPER_ASSET)
    compiled = mujoco.MjModel.from_xml_path(str(HOPPER_ASSET))
    for body in model.bodies:
        i = compiled.body(body.name).id
        assert body.mass == pytest.approx(compiled.body_mass[i], rel=1e-12)
        np.testing.assert_allclose(body.com, compiled.body_ipos[i], atol=1e-12)
        np.testing.assert_allclose(body.inertia_diagonal, compiled.body_inertia[i], rtol=1e-10)
    assert [j.name for j in model.joints] == [compiled.joint(i).name for i in range(compiled.njnt)]
    assert model.timestep == compiled.opt.timestep
    assert [a.gear for a in model.actuators] == [200.0, 200.0, 200.0]


def test_reader_refuses_foreign_file(tmp_path):
    bad = tmp_path / "robot.xml"
    bad.write_text("<robot name='x'/>")
    with pytest.raises(mjcf.MJCFError, match="not an MJCF file"):
        mjcf.load(bad)
    with pytest.raises(mjcf.MJCFError, match="cannot read"):
        mjcf.load(tmp_path / "missing.xml")


def test_joint_order_and_dt(backend):
    sim = make_backend(backend)
    assert sim.joint_names == ("rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint")
    assert sim.actuated_joints == ("thigh_joint", "leg_joint", "foot_joint")
    assert sim.body_names == ("torso", "thigh", "leg", "foot")
    assert sim.dt == 0.002
    sim.close()


def test_state_round_trip(backend):
    sim = make_backend(backend)
    qpos = np.array([0.3, 1.2, 0.05, -0.4, -0.3, 0.2])
    qvel = np.array([0.5, -0.2, 0.1, 1.0, -2.0, 0.3])
    sim.set_state(qpos, qvel)
    q, v = sim.get_state()
    np.testing.assert_allclose(q, qpos, atol=1e-12)
    np.testing.assert_allclose(v, qvel, atol=1e-12)
    sim.close()


def test_mass_round_trip_scales_inertia(backend):
    """Set a mass, read it back from the engine; the inertia scales by the same factor."""
    sim = make_backend(backend)
    nominal = sim.nominal_masses
    before = sim.body_inertia("torso")
    sim.set_parameters(PhysicalParameters(body_masses={"torso": 2.0 * nominal["torso"], "foot": 4.2}))
    params = sim.get_parameters()
    assert params.body_masses["torso"] == pytest.approx(2.0 * nominal["torso"])
    assert params.body_masses["foot"] == pytest.approx(4.2)
    np.testing.assert_allclose(sim.body_inertia("torso"), 2.0 * before, rtol=1e-9)
    sim.close()


def test_other_parameters_round_trip(backend):
    sim = make_backend(backend)
    sim.set_parameters(PhysicalParameters(hinge_damping=2.5, hinge_armature=0.7, friction_scale=0.5, gear=150.0))
    params = sim.get_parameters()
    assert params.hinge_damping == pytest.approx(2.5)
    assert params.hinge_armature == pytest.approx(0.7)
    assert params.friction_scale == pytest.approx(0.5)
    assert params.gear == pytest.approx(150.0)
    sim.close()


def test_unknown_body_is_refused(backend):
    sim = make_backend(backend)
    with pytest.raises(ValueError, match="unknown body 'head'"):
        sim.set_parameters(PhysicalParameters(body_masses={"head": 1.0}))
    with pytest.raises(ValueError, match="unknown body 'head'"):
        sim.in_contact("head")
    sim.close()


def test_same_state_same_step(backend):
    """set_state clears warm starts: stepping twice from one state gives bit-identical results."""
    sim = make_backend(backend)
    ctrl = np.array([0.3, -0.8, 0.5])
    results = []
    for _ in range(2):
        sim.set_state(INIT_QPOS, ZERO)
        for _ in range(40):
            sim.step(ctrl, 4)
        results.append(np.concatenate(sim.get_state()))
    np.testing.assert_array_equal(results[0], results[1])
    sim.close()


def test_gear_scales_response(backend):
    """Doubling the gear doubles the torque: the first joint acceleration from rest doubles."""
    sim = make_backend(backend)
    qpos = np.array([0.0, 2.0, 0.0, -0.5, -0.5, 0.0])  # in the air, away from limits
    deltas = []
    for gear in (100.0, 200.0):
        sim.set_parameters(PhysicalParameters(gear=gear))
        sim.set_state(qpos, ZERO)
        sim.step(np.array([0.0, 0.0, 0.5]), 1)
        deltas.append(sim.get_state()[1][5])
    assert deltas[1] / deltas[0] == pytest.approx(2.0, rel=0.05)
    sim.close()


def test_foot_contact(backend):
    sim = make_backend(backend)
    sim.set_state(INIT_QPOS, ZERO)
    sim.step(np.zeros(3), 1)
    assert not sim.in_contact("foot")
    for _ in range(200):  # let it fall onto its foot
        sim.step(np.zeros(3), 1)
    assert sim.in_contact("foot")
    sim.close()


def test_pybullet_armature_emulation_reflects_inertia():
    """The rotor spins at N times the hinge's speed, so it reflects N^2 * I_rotor = the armature."""
    sim = make_backend("pybullet", rotor_gear_ratio=40.0)
    sim.set_state(np.array([0.0, 2.0, 0.0, -0.5, -0.5, 0.0]), ZERO)
    sim.step(np.array([0.5, -0.5, 0.5]), 10)
    hinge_velocity = sim.get_state()[1][3:]
    import pybullet

    rotor_velocity = [
        pybullet.getJointState(sim._robot, r, physicsClientId=sim._client)[1] for r in sim._rotor_index
    ]
    np.testing.assert_allclose(rotor_velocity, 40.0 * hinge_velocity, rtol=1e-3)
    assert sim.get_parameters().hinge_armature == pytest.approx(1.0)
    sim.close()


def test_damping_slows_a_spinning_foot(backend):
    """Hinge damping acts in the engine: a foot spun at 3 rad/s in the air slows as exp(-d t / I)."""
    spin = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    qpos = np.array([0.0, 2.0, 0.0, -0.5, -0.5, 0.0])
    final = {}
    for damping in (0.0, 50.0):
        sim = make_backend(backend)
        sim.set_parameters(PhysicalParameters(hinge_damping=damping))
        sim.set_state(qpos, spin)
        sim.step(np.zeros(3), 25)
        final[damping] = sim.get_state()[1][5]
        sim.close()
    assert final[0.0] == pytest.approx(3.0, abs=0.02)
    # MuJoCo gives 0.316 rad/s, PyBullet 0.283: both about a tenth of the start.
    assert 0.2 < final[50.0] < 0.45


def test_batched_rollout_matches_a_plain_loop(backend):
    """An engine's batched rollout (mujoco.rollout for MuJoCo) gives what stepping one state at a time gives."""
    from backends.base import PhysicsBackend

    sim = make_backend(backend)
    rng = np.random.default_rng(3)
    n = 12
    qpos = np.tile([0.0, 1.25, 0.0, 0.0, 0.0, 0.0], (n, 1)) + rng.normal(0, 0.05, (n, 6))
    qvel = rng.normal(0, 0.5, (n, 6))
    ctrl = rng.uniform(-1, 1, (n, 3, 3))
    batched = sim.rollout(qpos, qvel, ctrl, 4)
    looped = PhysicsBackend.rollout(sim, qpos, qvel, ctrl, 4)
    assert batched[0].shape == (n, 3, 6)
    np.testing.assert_allclose(batched[0], looped[0], atol=1e-12)
    np.testing.assert_allclose(batched[1], looped[1], atol=1e-12)
    # One control step from a state is what the env's step does from the same state.
    sim.set_state(qpos[0], qvel[0])
    sim.step(ctrl[0, 0], 4)
    np.testing.assert_allclose(sim.get_state()[0], batched[0][0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="rollout takes qpos"):
        sim.rollout(qpos[:, :5], qvel, ctrl, 4)
    sim.close()


def test_rollout_variants_is_each_variant_rolled_out_in_turn(backend):
    """Rows under different parameter sets in one call give what setting each set and rolling out its rows
    gives; variants apply on top of the current parameters, which are in place again afterwards."""
    from backends.base import PhysicalParameters

    sim = make_backend(backend)
    sim.set_parameters(PhysicalParameters(body_masses={"leg": 3.0}))
    before = sim.get_parameters()
    variants = [PhysicalParameters(body_masses={"torso": 2.5}),
                PhysicalParameters(body_masses={"thigh": 5.0}, gear=150.0),
                PhysicalParameters()]
    rng = np.random.default_rng(4)
    n = 15
    qpos = np.tile([0.0, 1.25, 0.0, 0.0, 0.0, 0.0], (n, 1)) + rng.normal(0, 0.05, (n, 6))
    qvel = rng.normal(0, 0.5, (n, 6))
    ctrl = rng.uniform(-1, 1, (n, 2, 3))
    rows = rng.integers(0, len(variants), n)
    got_qpos, got_qvel = sim.rollout_variants(variants, rows, qpos, qvel, ctrl, 4)
    assert sim.get_parameters() == before
    for j, variant in enumerate(variants):
        picked = rows == j
        sim.set_parameters(before.updated(variant))
        want_qpos, want_qvel = sim.rollout(qpos[picked], qvel[picked], ctrl[picked], 4)
        np.testing.assert_allclose(got_qpos[picked], want_qpos, atol=1e-12)
        np.testing.assert_allclose(got_qvel[picked], want_qvel, atol=1e-12)
    assert sim.get_parameters().body_masses["leg"] == 3.0 and sim.get_parameters().gear == before.gear
    # the torso variant changed the motion (the variants are not ignored)
    sim.set_parameters(before)
    plain_qpos, _ = sim.rollout(qpos, qvel, ctrl, 4)
    assert np.abs(plain_qpos[rows == 0] - got_qpos[rows == 0]).max() > 1e-6
    assert sim.rollout_variants(variants, np.zeros(0, int), qpos[:0], qvel[:0], ctrl[:0], 4)[0].shape == (0, 2, 6)
    with pytest.raises(ValueError, match="variant indices must lie in"):
        sim.rollout_variants(variants, np.full(n, 3), qpos, qvel, ctrl, 4)
    with pytest.raises(ValueError, match="one integer variant index per row"):
        sim.rollout_variants(variants, rows[:-1], qpos, qvel, ctrl, 4)
    sim.close()


def test_contact_is_that_of_the_state_just_set(backend):
    """in_contact after set_state reports the new pose, not the last step's (PyBullet keeps stale points)."""
    sim = make_backend(backend)
    standing, flying = np.array([0.0, 1.2, 0.0, 0.0, 0.0, 0.0]), np.array([0.0, 1.6, 0.0, 0.0, 0.0, 0.0])
    for qpos, touching in ((flying, False), (standing, True), (flying, False), (standing, True)):
        sim.set_state(qpos, np.zeros(6))
        assert sim.in_contact("foot") is touching
    np.testing.assert_array_equal(sim.contacts(np.stack([flying, standing]), np.zeros((2, 6)), "foot"), [False, True])
    sim.close()


def test_every_engine_setting_refuses_a_value_of_the_wrong_type(backend):
    """Each setting is checked against its constructor annotation before the engine is built; the engine's
    defaults pass the same check."""
    import inspect

    from backends.registry import backend_settings, check_settings

    defaults = {n: p.default for n, p in inspect.signature(backend_class(backend)).parameters.items() if n != "asset"}
    check_settings(backend, defaults)
    for name in backend_settings(backend):
        with pytest.raises(ValueError, match=f"^{name} must be .*, got 'abc'$"):
            make_backend(backend, **{name: "abc"})
    count = {"mujoco": "threads", "pybullet": "solver_iterations"}[backend]  # an integer setting: a count
    with pytest.raises(ValueError, match=f"^{count} must be a positive integer"):
        make_backend(backend, **{count: 0})


def test_an_unknown_engine_setting_is_a_value_error_naming_the_valid_ones(backend):
    from backends.registry import backend_settings

    valid = backend_settings(backend)
    assert valid and "asset" not in valid
    with pytest.raises(ValueError, match=f"unknown setting\\(s\\) warp for backend {backend}; valid: {valid[0]}"):
        make_backend(backend, warp=1)
