"""Detection limits on both engines: every effect the verdict does not name gets one, sensor noise makes
them larger, and an effect at 3 times its limit is named while one at 0.3 times it is not; and a case's
lambda (:mod:`dr_bench.diagnosis.power`)."""

from __future__ import annotations

import numpy as np

from dr_bench.cli.diagnose import summary_lines
from dr_bench.diagnosis import DiagnosisConfig, diagnose, validate_report
from dr_bench.diagnosis.power import case_lambdas, oracle_power, reading_lambda, report_alpha
from dr_bench.domain.parameters import TARGET
from dr_bench.rollout.collection import collect
from dr_bench.rollout.replay import make_simulator
from dr_bench.rollout.sensor_noise import add_sensor_noise

FAST = DiagnosisConfig(fit_rows=300, fit_rows_unbatched=150, horizon_starts=30, horizon_steps=(1, 2, 4, 8))
LIBRARY = ["torso_mass", "actuator_gain"]


def _data(backend: str, effects: list[str] | None = None, noise: float = 0.02):
    real = collect(backend, "target", "smooth", episodes=30, seed=1, effects=effects)
    return add_sensor_noise(real, noise, np.random.default_rng(0)) if noise else real


def test_limits_grow_with_noise_and_bound_what_is_named(backend):
    clean = diagnose(_data(backend, noise=0.0), backend, "target", effects=LIBRARY + ["action_delay"], config=FAST)
    noisy = diagnose(_data(backend), backend, "target", effects=LIBRARY + ["action_delay"], config=FAST)
    for report in (clean, noisy):
        validate_report(report)
        assert report["verdict"]["status"] == "no_gap"
        assert set(report["detection_limits"]) == set(LIBRARY + ["action_delay"])
        assert report["detection_limits"]["action_delay"]["change"] == [None, 1.0]  # one step shows
        assert 0 < report["timing"]["detection_limits_transitions"] < 0.2 * report["timing"]["replayed_transitions"]
    for name in LIBRARY:
        quiet, loud = clean["detection_limits"][name], noisy["detection_limits"][name]
        assert quiet["unit"] == loud["unit"] and quiet["reference"] == loud["reference"]
        assert loud["replayed"] == [False, True]  # checked up, the way down on the secant through that replay
        for side, sign in ((0, -1), (1, 1)):
            assert sign * loud["change"][side] > sign * quiet["change"][side] > 0
            assert 5 < loud["lambda_at_change"][side] < 20  # the replay checks the linearized solve
    line = next(line for line in summary_lines(noisy) if line.startswith("these data would not show: "))
    assert "a torso_mass change within -" in line and "an actuator_gain change within -" in line

    limit = noisy["detection_limits"]["torso_mass"]
    for factor, named in ((3.0, True), (0.3, False)):
        mass = limit["reference"] + factor * limit["change"][1]
        report = diagnose(_data(backend, [f"torso_mass={mass}"]), backend, "target", effects=LIBRARY, config=FAST)
        assert ("torso_mass" in report["verdict"]["effects"]) == named, (factor, report["verdict"])
        if named:
            assert report["verdict"]["status"] == "explained"
            assert abs(report["verdict"]["params"]["torso_mass"] - mass) < abs(limit["change"][1])
        else:
            assert "torso_mass" in report["detection_limits"]


def test_a_case_s_lambda_grows_with_its_effect(backend):
    sim = make_simulator(backend)
    try:
        lams = {gain: case_lambdas(_data(backend, [f"actuator_gain={gain}", "torso_mass=4.0"]), sim, TARGET,
                                   {"actuator_gain": gain, "torso_mass": 4.0, "observation_noise": 0.02}, FAST)
                for gain in (0.99, 0.9)}
    finally:
        sim.close()
    assert set(lams[0.9]) == {"set", "actuator_gain", "torso_mass"}  # the noise is not replayed
    assert lams[0.9]["actuator_gain"] > 10 * lams[0.99]["actuator_gain"] > 0
    assert lams[0.9]["set"] > 1 and oracle_power(lams[0.9]["set"], report_alpha(FAST.z)) > 0.5


def test_a_reading_s_lambda_is_zero_for_the_truth_and_the_set_s_for_the_simulator(backend):
    truth = {"actuator_gain": 0.9, "torso_mass": 4.0, "observation_noise": 0.02}
    real = _data(backend, ["actuator_gain=0.9", "torso_mass=4.0"])
    sim = make_simulator(backend)
    try:
        lams = case_lambdas(real, sim, TARGET, truth, FAST)
        same = reading_lambda(real, sim, TARGET, truth, {"actuator_gain": 0.9, "torso_mass": 4.0}, FAST)
        nominal = reading_lambda(real, sim, TARGET, truth, {}, FAST)
        gain_alone = reading_lambda(real, sim, TARGET, truth, {"actuator_gain": 0.9}, FAST)
    finally:
        sim.close()
    assert same == 0.0  # the same predictions: no change to test
    assert nominal == lams["set"]
    assert gain_alone == lams["torso_mass"]  # the truth with the torso back at the simulator's

