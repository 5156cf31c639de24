"""The gap diagnosis on both engines: it recovers a known effect, answers "unexplained" when the true
effect is withheld and "no_gap" on clean (noisy) data; the report follows its schema; the commands
refuse bad input with one line and write nothing."""

from __future__ import annotations

import copy
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from dr_bench.cli import main
from dr_bench.cli.common import domain_arg
from dr_bench.diagnosis import DiagnosisConfig, diagnose, prepare, split_episodes, validate_report
from dr_bench.diagnosis.suite import (
    CaseSpec, case_data, make_case, make_case_by_size, observation_only, runner, score_case,
)
from dr_bench.errors import DataError
from dr_bench.io import LOCK_FILE
from dr_bench.rollout.collection import collect
from dr_bench.rollout.sensor_noise import add_sensor_noise
from dr_bench.transitions.npz import Transitions, validate, write_transitions

# Small and quick: a few hundred fitting rows, short horizons (the defaults are for real data sizes).
FAST = DiagnosisConfig(fit_rows=300, fit_rows_unbatched=150, horizon_starts=30, horizon_steps=(1, 2, 4, 8))
_CACHE: dict[tuple, Transitions] = {}


def data(backend: str, effects=None, episodes: int = 30, seed: int = 1) -> Transitions:
    key = (backend, tuple(effects or ()), episodes, seed)
    if key not in _CACHE:
        _CACHE[key] = collect(backend, "target", "smooth", episodes=episodes, seed=seed, effects=effects)
    return _CACHE[key]


# ------------------------------------------------------------------------------- data and split
def test_split_keeps_whole_episodes_and_delays_actions():
    real = data("mujoco")
    d = prepare(real)
    fit, held = split_episodes(d, seed=0)
    assert len(set(d.episode[fit]) & set(d.episode[held])) == 0
    assert 0.2 < len(held) / len(d) < 0.45
    delayed = d.delayed_actions(2)
    a, b = d.bounds[3]
    np.testing.assert_array_equal(delayed[a:a + 2], 0.0)
    np.testing.assert_array_equal(delayed[a + 2:b], real.actions[a:b - 2])


def test_too_short_to_split():
    real = data("mujoco")
    a, b = real.episode_bounds()[2]
    with pytest.raises(ValueError, match="too short to split"):
        diagnose(real.select(np.arange(b)), "mujoco", "target", effects=["torso_mass"], config=FAST)


def test_sensor_noise_keeps_the_file_valid():
    noisy = add_sensor_noise(data("mujoco"), 0.02, np.random.default_rng(0))
    checked = validate({**noisy.arrays()})
    assert checked.has_state and not np.allclose(noisy.qpos, data("mujoco").qpos)


# ------------------------------------------------------------------------------------ verdicts
def test_recovers_a_known_effect(backend):
    real = data(backend, ["actuator_gain=0.7"])
    report = diagnose(real, backend, "target", effects=["actuator_gain", "torso_mass", "joint_damping"],
                      config=FAST)
    validate_report(report)
    verdict = report["verdict"]
    assert verdict["status"] == "explained" and verdict["effects"] == ["actuator_gain"]
    assert abs(verdict["params"]["actuator_gain"] - 0.7) < 0.035
    # The 95 % interval holds the fit and, on clean data (both engines replay exactly), the truth.
    low, high = verdict["intervals"]["actuator_gain"]
    assert low < verdict["params"]["actuator_gain"] < high and low < 0.7 < high
    assert high - low < 0.05
    assert report["candidates"][0]["effects"] == ["actuator_gain"] and verdict["explained"] > 0.8
    assert report["gap"]["after"] < 0.2 * report["gap"]["before"]
    assert report["horizon"][-1]["after"] < report["horizon"][-1]["before"]
    assert {w["signal"] for w in report["where"][:4]} <= {"vrooty", "vthigh", "vleg", "vfoot", "vx", "vz"}


def test_withheld_effect_gives_unexplained(backend):
    real = data(backend, ["actuator_gain=0.7"])
    report = diagnose(real, backend, "target", effects=["joint_armature", "torso_mass"], config=FAST)
    validate_report(report)
    assert report["verdict"]["status"] == "unexplained" and report["verdict"]["effects"] == []
    # armature stands in for the gain: it removes most of the gap, and the report names it as a stand-in
    assert "joint_armature" in report["stand_in"]["effects"] and report["stand_in"]["explained"] > 0.5
    assert report["stand_in"]["reasons"]


def test_clean_noisy_data_gives_no_gap(backend):
    real = add_sensor_noise(data(backend), 0.02, np.random.default_rng(0))
    report = diagnose(real, backend, "target", effects=["torso_mass", "actuator_gain"], config=FAST)
    validate_report(report)
    assert report["verdict"]["status"] == "no_gap"
    gap = report["gap"]
    # the floor is estimated, and close (PyBullet's rigid contacts make the noise's effect on the
    # velocities in stance strongly nonlinear: its floor is rougher)
    low, high = (0.75, 1.33) if backend == "mujoco" else (0.6, 1.7)
    assert low < gap["raw_before"] / gap["noise_floor"] < high
    assert sum(w["share"] for w in report["where"]) == pytest.approx(1.0)


def test_observation_only_file():
    real = observation_only(data("mujoco", ["actuator_gain=0.7"]))
    report = diagnose(real, "mujoco", "target", effects=["actuator_gain", "joint_armature"], config=FAST)
    assert not report["data"]["has_state"]
    assert report["verdict"]["effects"] == ["actuator_gain"]


def test_few_held_out_episodes_carry_a_caution():
    from dr_bench.cli.diagnose import summary_lines

    few = diagnose(data("mujoco", episodes=20), "mujoco", "target", effects=["torso_mass"], config=FAST)
    validate_report(few)
    assert 1 <= few["data"]["heldout_episodes"] < 10
    assert f"only {few['data']['heldout_episodes']} held-out episodes (of 20)" in few["data"]["caution"]
    assert any(line.startswith("caution: only") for line in summary_lines(few))
    many = diagnose(data("mujoco", episodes=60), "mujoco", "target", effects=["torso_mass"], config=FAST)
    validate_report(many)
    assert many["data"]["heldout_episodes"] >= 10 and "caution" not in many["data"]
    assert "horizon_explained" not in many["verdict"]  # the one-step test shows this gap
    assert "heldout_sampled_from" not in many["data"]
    sampled = diagnose(data("mujoco", episodes=60), "mujoco", "target", effects=["torso_mass"],
                       config=dataclasses.replace(FAST, heldout_rows_max=150))
    assert sampled["data"]["heldout_sampled_from"] == many["data"]["heldout_transitions"]
    assert 150 <= sampled["data"]["heldout_transitions"] < many["data"]["heldout_transitions"]
    assert not any(line.startswith("caution:") for line in summary_lines(many))


def test_delay_and_a_pair():
    real = data("mujoco", ["action_delay=2", "torso_mass=5.0"], episodes=40)
    report = diagnose(real, "mujoco", "target", effects=["action_delay", "torso_mass", "joint_damping"],
                      config=FAST)
    verdict = report["verdict"]
    assert verdict["status"] == "explained" and set(verdict["effects"]) == {"action_delay", "torso_mass"}
    assert verdict["params"]["action_delay"] == 2
    assert abs(verdict["params"]["torso_mass"] - 5.0) < 0.25


THREE = ["torso_mass=5.0", "actuator_gain=0.8", "joint_damping=2.0"]


def test_three_effects_at_once_are_selected_one_by_one():
    real = data("mujoco", THREE, episodes=40)
    report = diagnose(real, "mujoco", "target",
                      effects=["torso_mass", "actuator_gain", "joint_damping", "joint_armature", "foot_mass"], config=FAST)
    validate_report(report)
    verdict = report["verdict"]
    assert verdict["status"] == "explained"
    assert set(verdict["effects"]) == {"torso_mass", "actuator_gain", "joint_damping"}
    assert abs(verdict["params"]["torso_mass"] - 5.0) < 0.25
    assert abs(verdict["params"]["actuator_gain"] - 0.8) < 0.04
    steps = report["selection"]
    kept = [s for s in steps if s["accepted"]]
    assert len(kept) >= 1 and set(kept[-1]["effects"]) == set(verdict["effects"])
    assert all(s["z"] is None or s["z"] > 0 for s in kept) and steps[-1]["reason"]
    assert report["sets_fitted"] >= len(kept)


def test_one_of_three_withheld_is_unexplained():
    real = data("mujoco", THREE, episodes=40)
    report = diagnose(real, "mujoco", "target",
                      effects=["torso_mass", "joint_damping", "joint_armature", "foot_mass", "leg_mass"], config=FAST)
    validate_report(report)
    assert report["verdict"]["status"] == "unexplained" and report["stand_in"]["effects"]


def test_gymnasium_hopper_v5_is_the_kit_s_target_with_its_compiled_masses():
    # data made outside the kit: Gymnasium's Hopper-v5, whose MuJoCo compiles other link masses
    from dr_bench.rollout.collection import collect_gym

    real = collect_gym("Hopper-v5", policy="smooth", episodes=60, seed=0)
    report = diagnose(real, "mujoco", "target", config=FAST)
    verdict = report["verdict"]
    assert verdict["status"] == "explained"
    assert set(verdict["effects"]) == {"torso_mass", "thigh_mass", "leg_mass", "foot_mass"}
    for name, mass in {"torso_mass": 3.66519, "thigh_mass": 4.05789, "leg_mass": 2.78136, "foot_mass": 5.31557}.items():
        assert abs(verdict["params"][name] / mass - 1) < 0.02, name
    assert verdict["explained"] > 0.95


def test_a_long_recording_on_the_kit_s_engine_is_split_by_blocks(backend):
    real = collect(backend, "target", "random", episodes=1, seed=0, effects=["torso_mass=2.5"], max_episode_steps=400,
                   terminate_when_unhealthy=False)
    report = diagnose(real, backend, "target", effects=["torso_mass", "leg_mass"], config=FAST)
    assert report["data"]["split_by"] == "blocks" and report["data"]["caution"].startswith("1 episode: too few")
    assert abs(report["data"]["step_seconds"] / 0.008 - 1) < 0.03 and "step lasted" not in report["data"]["caution"]
    assert report["verdict"]["effects"] == ["torso_mass"]
    assert abs(report["verdict"]["params"]["torso_mass"] / 2.5 - 1) < 0.01


def test_data_recorded_at_another_rate_carry_a_caution():
    # Hopper-v5 with 2 physics steps per control step: 0.004 s, not the simulator's 0.008 s
    from dr_bench.rollout.collection import collect_gym

    real = collect_gym("Hopper-v5", {"frame_skip": 2}, policy="smooth", episodes=30, seed=1)
    report = diagnose(real, "mujoco", "target", effects=["torso_mass"], config=FAST)
    assert abs(report["data"]["step_seconds"] / 0.004 - 1) < 0.02
    assert "each step lasted 0.0040 s, not the simulator's 0.008 s" in report["data"]["caution"]


def test_progress_counts_every_replayed_step(backend):
    steps = []
    report = diagnose(data(backend), backend, "target", effects=["torso_mass"], config=FAST, progress=steps.append)
    timing = report["timing"]
    # the detection limits replay after the diagnosis; their steps are counted apart
    assert len(steps) > 10
    assert sum(steps) == timing["replayed_transitions"] + timing.get("detection_limits_transitions", 0)


def test_two_long_recordings_are_split_by_blocks():
    # one or two long runs are what a robot often records: Hopper-v5 kept running after it falls, 2 x 300 steps
    # of random torques (the smooth policy's fallen hopper lies too still to fit four masses exactly)
    from dr_bench.rollout.collection import collect_gym

    real = collect_gym("Hopper-v5", {"terminate_when_unhealthy": False}, policy="random", episodes=2, seed=0,
                       max_episode_steps=300)
    d = prepare(real)
    fit, held = split_episodes(d, seed=0)
    assert len(set(d.block[fit]) & set(d.block[held])) == 0 and set(d.episode[held]) <= {0, 1}
    report = diagnose(real, "mujoco", "target", config=FAST)
    validate_report(report)
    assert report["data"]["split_by"] == "blocks" and report["data"]["heldout_blocks"] >= 2
    assert report["data"]["caution"].startswith("2 episodes: too few to split by episode")
    verdict = report["verdict"]
    assert verdict["status"] == "explained"
    assert set(verdict["effects"]) == {"torso_mass", "thigh_mass", "leg_mass", "foot_mass"}
    assert abs(verdict["params"]["torso_mass"] / 3.66519 - 1) < 0.02


@pytest.mark.parametrize("old, new", [
    ('<option integrator="RK4" timestep="0.002"/>', '<option integrator="RK4" timestep="0.002" gravity="0 0 -9.0"/>'),
    ('<joint armature="1" damping="1" limited="true"/>', '<joint armature="1" damping="1" frictionloss="2" limited="true"/>'),
], ids=["gravity", "frictionloss"])
def test_an_effect_outside_the_library_is_unexplained(tmp_path, old, new):
    # Hopper-v5 under 9.0 m/s^2 of gravity, or with dry friction in its hinges: the library has neither, so
    # no set of its effects may be named as the cause, however much of the gap a stand-in removes
    import gymnasium

    from dr_bench.rollout.collection import collect_gym

    xml = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "hopper.xml"
    text = xml.read_text()
    assert old in text
    changed = tmp_path / "hopper.xml"
    changed.write_text(text.replace(old, new))
    real = collect_gym("Hopper-v5", {"xml_file": str(changed)}, policy="smooth", episodes=60, seed=0)
    report = diagnose(real, "mujoco", "target", config=FAST)
    validate_report(report)
    assert report["verdict"]["status"] == "unexplained" and report["stand_in"]["effects"]


def test_a_uniformly_heavier_robot_is_not_named_for_a_withheld_gain():
    # every inertia, the damping and the armature x k is exactly an actuator gain of 1/k: with the gain
    # excluded, selection finds that set, and the verdict must say the data cannot tell them apart
    real = data("mujoco", ["actuator_gain=0.75"], episodes=40)
    report = diagnose(real, "mujoco", "target", exclude=["actuator_gain", "observation_noise"], config=FAST)
    validate_report(report)
    assert report["verdict"]["status"] == "unexplained" and "actuator_gain alone at 0.75" in report["verdict"]["reason"]
    stand_in = report["stand_in"]
    assert {"torso_mass", "joint_damping", "joint_armature"} <= set(stand_in["effects"]) and stand_in["explained"] > 0.999


def test_scale_equivalent_of_a_common_scaling():
    from dr_bench.diagnosis.scaling import scale_equivalent
    from dr_bench.domain.parameters import TARGET

    scaled = {n: 1.25 * getattr(TARGET, n) for n in ("torso_mass", "thigh_mass", "leg_mass", "foot_mass")}
    scaled |= {"joint_damping": 1.25 * TARGET.joint_damping, "joint_armature": 1.25 * TARGET.joint_armature}
    name, value = scale_equivalent(scaled, TARGET)
    assert name == "actuator_gain" and value == pytest.approx(0.8)
    assert scale_equivalent({**scaled, "ground_friction": 2.0}, TARGET)[0] == "actuator_gain"
    # all but the armature scaled, the gain too: the armature over k
    no_armature = {**{k: v for k, v in scaled.items() if k != "joint_armature"}, "actuator_gain": 1.25}
    name, value = scale_equivalent(no_armature, TARGET)
    assert name == "joint_armature" and value == pytest.approx(TARGET.joint_armature / 1.25)
    assert scale_equivalent({**scaled, "joint_armature": TARGET.joint_armature}, TARGET) is None  # not one factor
    masses_only = {k: v for k, v in scaled.items() if k.endswith("_mass")}
    assert scale_equivalent(masses_only, TARGET) is None  # two of the scale-invariant effects unscaled


def test_a_shared_scaling_of_part_of_a_set_is_read_as_a_stand_in():
    from dr_bench.diagnosis.scaling import scaled_stand_in
    from dr_bench.domain.parameters import TARGET

    # three masses x2.1 and the gain x1.6 (what a withheld armature of 0.5 with a gain of 0.78 was fitted as):
    # divided by 2.1, the same dynamics moves the gain, the leg mass, the damping and the armature
    k = 2.1
    fitted = {n: k * getattr(TARGET, n) for n in ("torso_mass", "thigh_mass", "foot_mass")}
    reading = scaled_stand_in({**fitted, "actuator_gain": 1.6, "ground_friction": 3.9}, TARGET)
    assert set(reading) == {"leg_mass", "joint_damping", "joint_armature", "actuator_gain"}
    assert reading["joint_armature"] == pytest.approx(TARGET.joint_armature / k)
    assert reading["actuator_gain"] == pytest.approx(1.6 / k)
    # a withheld gain of 1.20 fitted as three masses and the armature, all about x0.79 (suite case 121)
    case_121 = {"torso_mass": 2.9168, "thigh_mass": 3.0625, "foot_mass": 3.9975, "joint_armature": 0.8280}
    assert scaled_stand_in(case_121, TARGET)["actuator_gain"] == pytest.approx(1.24, abs=0.01)
    # every link 2.5-4.4 % heavier (Gymnasium's Hopper-v5) is read as the masses: the factor is small
    small = {"torso_mass": 3.66519, "thigh_mass": 4.05789, "leg_mass": 2.78136, "foot_mass": 5.31557}
    assert scaled_stand_in(small, TARGET) is None
    # two masses doubled: the other reading (five effects over 2) moves more effects than the set
    assert scaled_stand_in({n: 2 * getattr(TARGET, n) for n in ("thigh_mass", "foot_mass")}, TARGET) is None
    assert scaled_stand_in({"torso_mass": 2 * TARGET.torso_mass}, TARGET) is None  # one member: no shared factor


def test_every_link_heavier_is_the_link_masses_group(backend):
    # the masses MuJoCo >= 2.1.1 compiles for Gymnasium's Hopper-v5 (2.5-4.4 % above the kit's target)
    masses = {"torso_mass": 3.66519, "thigh_mass": 4.05789, "leg_mass": 2.78136, "foot_mass": 5.31557}
    real = data(backend, [f"{k}={v}" for k, v in masses.items()], episodes=40)
    report = diagnose(real, backend, "target", effects=[*masses, "actuator_gain", "joint_armature"], config=FAST)
    top, verdict = report["candidates"][0], report["verdict"]
    # both engines replay exactly: the group first, each mass within 2 %, the verdict names the four
    assert set(top["effects"]) == set(masses) and top["explained"] > 0.95
    for name, true in masses.items():
        assert abs(top["params"][name] / true - 1) < 0.02, name
    assert verdict["status"] == "explained" and set(verdict["effects"]) == set(masses)


def test_on_noise_free_data_a_small_member_beside_a_large_effect_is_kept(backend):
    # Hopper-v5's compiled masses and a gain of 0.8 (Gymnasium's Hopper-v5 with its gear at 160): the gain
    # makes most of the gap, so a mass 3 % off removes a few millionths of it. On noise-free data elimination
    # keeps a member whose dropping more than doubles what the set leaves (it used to need 1e-4 of the gap)
    masses = {"torso_mass": 3.66519, "thigh_mass": 4.05789, "leg_mass": 2.78136, "foot_mass": 5.31557}
    real = data(backend, [*(f"{k}={v}" for k, v in masses.items()), "actuator_gain=0.8"], episodes=40)
    report = diagnose(real, backend, "target", effects=[*masses, "actuator_gain", "joint_armature"], config=FAST)
    verdict = report["verdict"]
    assert verdict["status"] == "explained" and set(verdict["effects"]) == {*masses, "actuator_gain"}
    for name, true in masses.items():
        assert abs(verdict["params"][name] / true - 1) < 0.02, name


def test_a_group_s_unmoved_members_leave_the_addition():
    # two of the four link masses and the gain: the link_masses group, added to the gain, leaves the torso
    # and leg masses at the simulator's values; its moved members are the addition, so the verdict names
    # the three effects (the whole group failed "not moved" and the set was never found)
    real = data("mujoco", ["thigh_mass=3.03", "foot_mass=4.14", "actuator_gain=1.38"], episodes=40)
    masses = ["torso_mass", "thigh_mass", "leg_mass", "foot_mass"]
    report = diagnose(real, "mujoco", "target", effects=[*masses, "actuator_gain", "joint_armature"], config=FAST)
    verdict = report["verdict"]
    assert verdict["status"] == "explained", verdict["reason"]
    assert set(verdict["effects"]) == {"thigh_mass", "foot_mass", "actuator_gain"}
    assert abs(verdict["params"]["foot_mass"] / 4.14 - 1) < 0.03


# ------------------------------------------------------------------------------- the multi-step test
def test_the_multistep_floor_is_calibrated_at_the_truth(backend):
    # data made in the target domain under 2 % sensor noise: replayed in that same domain, the K-step
    # error is the simulated floor's, within its SE, while a 1 kg lighter torso shows over the horizon
    from dr_bench.diagnosis.context import Context
    from dr_bench.diagnosis.multistep import horizon_starts, multistep, passes
    from dr_bench.domain.parameters import SOURCE, TARGET
    from dr_bench.rollout.replay import make_simulator

    level = 0.02
    real = add_sensor_noise(data(backend, episodes=40), level, np.random.default_rng(0))
    sim = make_simulator(backend)
    try:
        ctx = Context.build(real, sim, TARGET, ["torso_mass"], FAST, seed=0)
        # the noise's true variance in standardized units: level x the state's spread, over the target's
        spread = np.hstack([np.vstack([real.qpos, real.next_qpos])[:, 1:], np.vstack([real.qvel, real.next_qvel])])
        sensor = (level * spread.std(axis=0) / ctx.data.scale) ** 2
        rows = horizon_starts(ctx, 16, 400)
        at_truth = multistep(ctx, TARGET, sensor, rows, (4, 8, 16))
        lighter = multistep(ctx, SOURCE, sensor, rows, (4, 8, 16))
    finally:
        sim.close()
    for p in at_truth:
        assert abs(p.excess) < 3 * p.se + 0.15 * p.floor, p
    assert passes(at_truth, 3.0, 0.15) and not passes(lighter, 3.0, 0.15)


def test_each_horizon_is_scored_on_the_starts_that_last_it(backend):
    # a start is rolled out past its episode's end, and its error read only at horizons it lasts: the
    # 4-step errors are those of a 4-step rollout, and the short horizon keeps more starts than the long one
    from dr_bench.diagnosis.context import Context
    from dr_bench.diagnosis.multistep import horizon_starts, multistep, remaining_rows
    from dr_bench.domain.parameters import SOURCE
    from dr_bench.rollout.replay import make_simulator

    real = data(backend, episodes=30)
    sim = make_simulator(backend)
    try:
        ctx = Context.build(real, sim, SOURCE, ["torso_mass"], FAST, seed=0)
        rows = horizon_starts(ctx, 4, 400)
        sensor = np.full(11, 1e-4)
        long, short = multistep(ctx, SOURCE, sensor, rows, (4, 16)), multistep(ctx, SOURCE, sensor, rows, (4,))
    finally:
        sim.close()
    if backend == "mujoco":
        np.testing.assert_allclose(long[0].errors, short[0].errors, rtol=1e-12, atol=0)
    else:  # a PyBullet replay depends a little on what its client simulated before (9 of 116 rows moved by < 1 %)
        relative = np.abs(long[0].errors / short[0].errors - 1)
        assert np.median(relative) < 1e-12 and relative.max() < 0.02
    assert long[0].starts == len(rows) > long[1].starts == (remaining_rows(ctx, rows) >= 16).sum() > 0


def test_a_cause_under_sensor_noise_is_named_and_a_withheld_one_is_not():
    # a 5 % weaker motor under 2 % sensor noise hides in the one-step floor's uncertainty; the multi-step
    # test shows the gap over the horizon, the gain removes it there, armature (its stand-in) does not
    real = add_sensor_noise(data("mujoco", ["actuator_gain=0.95"], episodes=60), 0.02, np.random.default_rng(0))
    report = diagnose(real, "mujoco", "target", effects=["actuator_gain", "joint_armature", "torso_mass"], config=FAST)
    validate_report(report)
    tests = {tuple(m["effects"]): m for m in report["multistep"]}
    assert not tests[()]["passes"]
    assert report["verdict"]["status"] == "explained" and report["verdict"]["effects"] == ["actuator_gain"]
    assert tests[("actuator_gain",)]["passes"]
    withheld = diagnose(real, "mujoco", "target", effects=["joint_armature", "torso_mass"], config=FAST)
    validate_report(withheld)
    assert withheld["verdict"]["status"] == "unexplained"
    stand_in = {tuple(m["effects"]): m for m in withheld["multistep"]}[tuple(withheld["stand_in"]["effects"])]
    assert not stand_in["passes"]
    assert any("grows over the horizon" in r for r in withheld["stand_in"]["reasons"])


def test_a_cause_under_sensor_noise_is_named_on_pybullet_and_a_withheld_one_is_not():
    # the same weaker motor on PyBullet, whose smooth-policy episodes are short: 200 episodes give about
    # 3,500 rows (60 gave 958, on which the withheld gain's stand-in, armature, was named)
    real = add_sensor_noise(data("pybullet", ["actuator_gain=0.95"], episodes=200), 0.02, np.random.default_rng(0))
    report = diagnose(real, "pybullet", "target", effects=["actuator_gain", "joint_armature", "torso_mass"], config=FAST)
    validate_report(report)
    assert report["verdict"]["status"] == "explained" and report["verdict"]["effects"] == ["actuator_gain"]
    assert abs(report["verdict"]["params"]["actuator_gain"] / 0.95 - 1) < 0.03
    withheld = diagnose(real, "pybullet", "target", effects=["joint_armature", "torso_mass"], config=FAST)
    assert withheld["verdict"]["status"] == "unexplained"


def test_selection_on_the_multistep_error_finds_what_one_step_noise_hides():
    # suite case 10: a torso (4.60 kg) and a thigh mass (3.06 kg) under 5 % sensor noise. Adding the thigh
    # to the torso is not significant on the one-step error, but the torso alone fails the multi-step
    # test; selection on the multi-step error adds the thigh, and the pair passes
    spec = make_case_by_size(10, 0)
    assert set(spec.effects) == {"torso_mass", "thigh_mass"} and spec.noise == 0.05
    report = diagnose(case_data(spec), "mujoco", "target", effects=["torso_mass", "thigh_mass", "actuator_gain",
                      "joint_armature"], config=FAST, seed=spec.seed)
    validate_report(report)
    grown = [s for s in report["selection"] if s["reason"] == "significant on the multi-step error"]
    assert grown and grown[0]["added"] == ["thigh_mass"] and grown[0]["z"] > 3
    # every set of two or more the selection fitted counts, the tries it did not keep too
    assert report["sets_fitted"] >= sum(len(s["tried"]) for s in grown)
    assert report["verdict"]["status"] == "explained"
    assert set(report["verdict"]["effects"]) == {"torso_mass", "thigh_mass"}


def test_the_verdict_names_the_set_selection_kept_not_a_subset_that_also_reaches_the_floor():
    # suite case 25: armature x1.84 and foot mass 3.75 kg under 5 % sensor noise, a short file. Adding the
    # foot mass is significant (paired), but both sets reach the floor, so both explain 100 % and the
    # ranking alone would name the armature by itself
    spec = make_case_by_size(25, 0)
    assert set(spec.effects) == {"joint_armature", "foot_mass"} and spec.noise == 0.05 and spec.short
    report = diagnose(case_data(spec), "mujoco", "target", seed=spec.seed)
    validate_report(report)
    added = [s for s in report["selection"] if s["accepted"] and s["added"] == ["foot_mass"]]
    assert added and added[0]["z"] > 3
    assert report["verdict"]["status"] == "explained"
    assert set(report["verdict"]["effects"]) == {"joint_armature", "foot_mass"}


def test_the_verdict_names_the_set_selection_kept_on_pybullet():
    # suite case 135 (PyBullet, 0.5 % sensor noise): a foot mass of 7.42 kg and a 2-step action delay. The pair
    # is selected, and both it and the delay alone reach the floor
    spec = make_case_by_size(135, 0)
    assert spec.backend == "pybullet" and set(spec.effects) == {"foot_mass", "action_delay"}
    report = diagnose(case_data(spec), "pybullet", "target", seed=spec.seed)
    validate_report(report)
    assert any(s["accepted"] and s["added"] == ["foot_mass"] for s in report["selection"])
    assert report["verdict"]["status"] == "explained"
    assert set(report["verdict"]["effects"]) == {"foot_mass", "action_delay"}


def test_a_withheld_mass_seen_only_without_the_extreme_rows_is_not_named_as_another():
    # suite case 27 (PyBullet, 1 % sensor noise): the thigh 32 % heavier, withheld. The leg mass improves the
    # held-out predictions significantly only once the rows PyBullet replays worst are left out; that alone
    # must not show the gap and let the leg stand in for the thigh
    spec = make_case_by_size(27, 0)
    assert spec.kind == "withheld" and spec.backend == "pybullet" and spec.exclude == ["thigh_mass"]
    report = diagnose(case_data(spec), "pybullet", "target", exclude=spec.exclude, seed=spec.seed)
    validate_report(report)
    assert report["verdict"]["status"] != "explained"
    assert not (report["detected_by"] or "").startswith("held-out improvement")


def named_and_not_when_withheld(spec: CaseSpec) -> dict:
    """Diagnose suite case ``spec``: its effects are named; with them withheld, no verdict is
    ``explained``. Returns the first report."""
    real = case_data(spec)
    report = diagnose(real, spec.backend, "target", seed=spec.seed)
    validate_report(report)
    assert report["verdict"]["status"] == "explained" and sorted(report["verdict"]["effects"]) == sorted(spec.effects)
    withheld = diagnose(real, spec.backend, "target", exclude=list(spec.effects), seed=spec.seed)
    assert withheld["verdict"]["status"] != "explained"
    return report


def test_a_cause_only_the_multistep_test_sees_is_named_on_strong_evidence_and_a_withheld_one_is_not():
    # suite case 131 (PyBullet, 2 % sensor noise): the hinges' damping at 0.28 (nominal 1.0) hides in the
    # one-step floor; refitted on the multi-step error it predicts the horizon better by 8.8 SE and passes
    # the test there. Withheld, nothing takes its place
    spec = make_case_by_size(131, 0)
    assert spec.backend == "pybullet" and set(spec.effects) == {"joint_damping"} and spec.noise == 0.02
    report = named_and_not_when_withheld(spec)
    assert "multi-step test" in report["detected_by"]
    # its one-step share is noise: the verdict gives the share of the simulator's multi-step excess removed
    from dr_bench.cli.diagnose import summary_lines

    assert 0.75 <= report["verdict"]["horizon_explained"] <= 1 and report["verdict"]["horizon_steps"] in (4, 8, 16)
    assert "-step error above the noise floor" in summary_lines(report)[0]


def test_a_set_that_reaches_the_floor_still_gains_an_effect_the_horizon_shows():
    # suite case 165 (MuJoCo, 2 % noise, a short file): a stronger motor and a lighter leg. The gain alone
    # passes both tests (the leg's share hides in their tolerances); on the multi-step error, adding the
    # leg gains 7.4 SE
    spec = make_case_by_size(165, 0)
    assert set(spec.effects) == {"actuator_gain", "leg_mass"} and spec.noise == 0.02
    report = diagnose(case_data(spec), "mujoco", "target", seed=spec.seed)
    validate_report(report)
    assert report["verdict"]["status"] == "explained"
    assert set(report["verdict"]["effects"]) == {"actuator_gain", "leg_mass"}
    assert any(s["accepted"] and s["added"] == ["leg_mass"] for s in report["selection"])


def test_a_numerically_tiny_gain_does_not_grow_a_set_that_passes():
    # suite case 40 (MuJoCo, no noise, observations only): the thigh alone is exact (to 1e-6); on the
    # multi-step error a friction then "gains" 13 SE, but 1e-15 of the simulator's excess: not an effect
    spec = make_case_by_size(40, 0)
    assert set(spec.effects) == {"thigh_mass"} and spec.noise == 0.0
    report = diagnose(case_data(spec), spec.backend, "target", seed=spec.seed)
    validate_report(report)
    assert report["verdict"]["status"] == "explained" and report["verdict"]["effects"] == ["thigh_mass"]


def test_a_stand_in_that_leaves_a_sliver_of_a_large_gap_over_the_horizon_is_not_a_cause():
    # suite case 79 (MuJoCo, 1 % noise, a short file): damping x2.6 withheld beside a thigh, a foot and a
    # friction. Torso, foot and friction pass the one-step test but leave 4.6 floors at 4 steps (7 SE);
    # that is 3e-4 of the simulator's excess, which a tolerance of 2 % of it let through
    spec = make_case_by_size(79, 0)
    assert spec.kind == "multi_withheld" and spec.exclude == ["joint_damping"] and spec.noise == 0.01
    report = diagnose(case_data(spec), spec.backend, "target", exclude=spec.exclude, seed=spec.seed)
    validate_report(report)
    assert report["verdict"]["status"] == "unexplained"


def test_a_cause_whose_horizon_error_is_within_the_floor_s_own_error_is_named():
    # suite case 182 (MuJoCo, 2 % noise, a short file): the thigh mass, fitted, leaves 0.39 of the
    # simulated floor above it at 4 steps (4.4 SE; the sensor-noise estimate behind the floor is itself
    # that far off), which a tolerance of 0.05 of the floor called unexplained
    spec = make_case_by_size(182, 0)
    assert set(spec.effects) == {"thigh_mass"} and spec.noise == 0.02 and not spec.exclude
    report = diagnose(case_data(spec), spec.backend, "target", seed=spec.seed)
    validate_report(report)
    assert report["verdict"]["status"] == "explained" and report["verdict"]["effects"] == ["thigh_mass"]


def test_of_two_readings_up_to_a_common_scaling_the_smaller_is_named():
    # suite case 138 (MuJoCo, no noise): torso and thigh masses, damping and armature. Selection ends with
    # every mass and the gain, which is the same dynamics scaled by one factor (scaling.SCALE_INVARIANT);
    # the four-effect reading passes the same tests and is named, at the true values
    spec = make_case_by_size(138, 0)
    assert set(spec.effects) == {"torso_mass", "thigh_mass", "joint_damping", "joint_armature"} and spec.noise == 0.0
    report = diagnose(case_data(spec), spec.backend, "target", seed=spec.seed)
    validate_report(report)
    verdict = report["verdict"]
    assert verdict["status"] == "explained" and set(verdict["effects"]) == set(spec.effects)
    assert "actuator_gain" in verdict["reason"] and "common scaling" in verdict["reason"]
    for name, true in spec.effects.items():
        assert verdict["params"][name] == pytest.approx(true, rel=0.05)


def test_a_cause_need_not_remove_most_of_the_gap_at_every_horizon_that_shows_it():
    # suite case 196 (PyBullet, 2 % noise, observations only, a short file): the foot mass, fitted, removes
    # 97 % of the simulator's excess at 16 steps (6.4 SE) but 65 % at 8 (6.8 SE, where the floor's own
    # error is of that size). Withheld, nothing takes its place
    spec = make_case_by_size(196, 0)
    assert spec.backend == "pybullet" and set(spec.effects) == {"foot_mass"} and spec.noise == 0.02
    named_and_not_when_withheld(spec)


def test_a_gap_only_the_multistep_test_sees_is_not_called_no_gap():
    # joint damping x1.3 under 2 % sensor noise: no effect improves the one-step predictions significantly,
    # but the error over 8 steps stands above the simulated floor; the damping gains there by 3.4 SE, too
    # little to name it (multistep_name_z)
    real = add_sensor_noise(data("mujoco", ["joint_damping=1.3"], episodes=60), 0.02, np.random.default_rng(0))
    report = diagnose(real, "mujoco", "target", config=FAST)
    validate_report(report)
    assert report["verdict"]["status"] != "no_gap" and "multi-step test" in report["detected_by"]
    assert report["verdict"]["effects"] in ([], ["joint_damping"])  # named right, or a hedge; never a wrong cause
    withheld = diagnose(real, "mujoco", "target", exclude=["joint_damping"], config=FAST)
    assert withheld["verdict"]["status"] != "explained"


# -------------------------------------------------------------------------------------- schema
def test_report_schema_rejects_broken_reports():
    real = data("mujoco", ["actuator_gain=0.7"])
    report = json.loads(json.dumps(diagnose(real, "mujoco", "target", effects=["actuator_gain"], config=FAST)))
    validate_report(report)
    for key in ("where", "horizon", "candidates", "verdict", "gap", "return_gap"):
        assert key in report
    bad = copy.deepcopy(report)
    bad["where"][0]["share"] += 0.5
    with pytest.raises(ValueError, match="sum"):
        validate_report(bad)
    bad = copy.deepcopy(report)
    bad["verdict"]["status"] = "unexplained"
    with pytest.raises(ValueError, match="empty effects"):
        validate_report(bad)
    # the cause leads the candidates even when a set grown on the multi-step error explains a hair less;
    # the rest stay best first
    assert report["verdict"]["status"] == "explained"
    cause = report["candidates"][0]
    best, worse = copy.deepcopy(cause), copy.deepcopy(cause)
    worse["explained"] = cause["explained"] - 0.5
    led = copy.deepcopy(report)
    led["candidates"] = [{**cause, "explained": cause["explained"] - 1e-9}, best, worse]
    validate_report(led)
    bad = copy.deepcopy(report)
    bad["candidates"] = [cause, worse, best]
    with pytest.raises(ValueError, match="sorted"):
        validate_report(bad)
    bad = copy.deepcopy(report)
    bad["candidates"][0]["params"] = {"actuator_gain": {"gain": 1.0}}  # a value wrapped as it once was
    with pytest.raises(ValueError):
        validate_report(bad)
    bad = copy.deepcopy(report)
    del bad["gap"]
    with pytest.raises(ValueError, match="gap"):
        validate_report(bad)


# ----------------------------------------------------------------------------------------- CLI
def test_cli_writes_report_and_plots(tmp_path, capsys):
    path = tmp_path / "real.npz"
    write_transitions(path, data("mujoco", ["torso_mass=2.53429174"]))
    out = tmp_path / "out" / "report.json"
    assert main(["diagnose", str(path), "--backend", "mujoco", "--domain", "target", "--effects",
                 "torso_mass,actuator_gain", "--set", "z=3.5", "--set", "fit.gn_steps=5", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    validate_report(report)
    assert report["settings"] == {"z": 3.5, "fit.gn_steps": 5}
    assert report["verdict"]["effects"] == ["torso_mass"]
    assert abs(report["verdict"]["params"]["torso_mass"] - 2.534) < 0.1
    assert (tmp_path / "out" / "report_where.png").stat().st_size > 1000
    assert (tmp_path / "out" / "report_horizon.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "verdict: explained by torso_mass" in printed and "simulation" in printed


@pytest.mark.parametrize("case", ["missing", "broken", "short", "unknown", "exclude_all", "suffix", "option",
                                  "setting", "setting_value"])
def test_cli_bad_input_one_line_nothing_written(tmp_path, capsys, case):
    good = tmp_path / "real.npz"
    real = data("mujoco")
    write_transitions(good, real)
    out = tmp_path / "res" / "report.json"
    args = [str(good), "--backend", "mujoco", "--out", str(out)]
    if case == "missing":
        args[0] = str(tmp_path / "nope.npz")
    elif case == "broken":
        arrays = real.arrays()
        del arrays["rewards"]
        np.savez(tmp_path / "broken.npz", **arrays)
        args[0] = str(tmp_path / "broken.npz")
    elif case == "short":
        b = real.episode_bounds()[1][1]
        write_transitions(tmp_path / "short.npz", real.select(np.arange(b)))
        args[0] = str(tmp_path / "short.npz")
    elif case == "unknown":
        args += ["--effects", "torso_mass,warp_drive"]
    elif case == "exclude_all":
        args += ["--effects", "joint_armature", "--exclude", "joint_armature"]
    elif case == "suffix":
        args[-1] = str(tmp_path / "res" / "report.txt")
    elif case == "option":
        args += ["--backend-option", "no_such_option=1"]
    elif case == "setting":
        args += ["--set", "fit.no_such_setting=1"]
    elif case == "setting_value":
        args += ["--set", "heldout_fraction=1.5"]
    assert main(["diagnose", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dr-bench: error: ")
    assert not (tmp_path / "res").exists() or not any((tmp_path / "res").iterdir())


def test_cli_subprocess_exit_status(tmp_path):
    result = subprocess.run([sys.executable, "-m", "dr_bench.cli", "diagnose", str(tmp_path / "x.npz"), "--out",
                             str(tmp_path / "r.json")], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "does not exist" in result.stderr


# --------------------------------------------------------------------------------------- suite
def test_suite_cases_are_deterministic_and_scored():
    assert make_case(7, 3) == make_case(7, 3)
    kinds = [make_case_by_size(i, 0).kind for i in range(20)]
    assert kinds.count("single") == 7 and kinds.count("clean") == 3 and kinds.count("withheld") == 3
    assert kinds.count("multi") == 3 and kinds.count("multi_withheld") == 2 and kinds.count("pair") == 2
    withheld = next(make_case_by_size(i, 0) for i in range(10) if make_case_by_size(i, 0).kind == "withheld")
    assert withheld.exclude == list(withheld.effects)
    for multi in (make_case_by_size(i, 0) for i in range(40) if kinds[i % 20] in ("multi", "multi_withheld")):
        assert 2 <= len(multi.effects) <= 4
        assert len(multi.exclude) == (1 if multi.kind == "multi_withheld" else 0)
        assert set(multi.exclude) <= set(multi.effects)
    report = {"verdict": {"status": "unexplained", "effects": [], "params": {}, "explained": 0.0},
              "candidates": [{"effects": ["joint_armature"], "params": {"joint_armature": 1.3}, "explained": 0.9}]}
    score = score_case(withheld, report)
    assert score["correct"] and not score["false_verdict"]


def test_suite_resumes_and_writes_tables(tmp_path, monkeypatch):

    calls = []

    def fake(spec, out_dir, baseline=False):
        calls.append(spec.index)
        report = {"verdict": {"status": "no_gap", "effects": [], "params": {}, "explained": 0.0}, "candidates": []}
        score = {**runner.score_case(spec, report), "visibility": {}}
        result = {"spec": runner.asdict(spec), "transitions": 100, "score": score,
                  "data_seconds": 0.0, "diagnosis_seconds": 0.1, "report": report}
        if spec.index < 2:  # cases diagnosed at another commit (a resumed suite may span several)
            result["provenance"] = {"git": {"commit": "abcdef1234", "dirty": False}}
        runner.atomic_write_json(out_dir / "cases" / f"{spec.name}.json", result)
        return result

    monkeypatch.setattr(runner, "run_case", fake)
    runner.run_suite(3, 0, tmp_path / "s", results_dir=tmp_path / "r", progress=False)
    runner.run_suite(4, 0, tmp_path / "s", results_dir=tmp_path / "r", progress=False)
    assert calls == [0, 1, 2, 3]
    for name in ("suite.md", "suite_cases.csv", "suite_summary.csv"):
        assert (tmp_path / "s" / name).is_file() and (tmp_path / "r" / name).is_file()
    assert "| all |" in (tmp_path / "s" / "suite.md").read_text()
    assert "Cases diagnosed at commit: abcdef1 (2), unknown (2)." in (tmp_path / "s" / "suite.md").read_text()
    assert not (tmp_path / "s" / LOCK_FILE).exists()
    calls.clear()
    runner.run_suite(20, 0, tmp_path / "w", results_dir=None, progress=False, kinds=["withheld", "multi_withheld"],
                     command="dr-bench diagnose-suite --cases 20 --seed 0 --kinds withheld,multi_withheld --out w")
    assert calls == [i for i in range(20) if runner.SCHEDULE[i] in ("withheld", "multi_withheld")]  # whole-suite numbers
    assert "`dr-bench diagnose-suite --cases 20 --seed 0 --kinds withheld,multi_withheld --out w`" in (
        tmp_path / "w" / "suite.md").read_text()  # the command it is given
    # --beside: suite "s" (seed 0) beside suite "w", written with the tables in both folders
    runner.run_suite(4, 0, tmp_path / "s", results_dir=tmp_path / "r", progress=False, beside=tmp_path / "w")
    for folder in ("s", "r"):
        text = (tmp_path / folder / "suite_beside.md").read_text()
        assert "beside=" in text and "# seed 0 (" in text and "seed 0 (4 cases), side by side" in text
    # --baseline on a finished suite adds the baseline to each case file, diagnosing nothing again
    added = []
    monkeypatch.setattr(runner, "add_baseline", lambda spec, done, out: added.append(spec.index) or
                        {**done, "baseline": {"status": "no_gap", "verdict_effects": "", "correct": True}})
    runner.run_suite(4, 0, tmp_path / "s", results_dir=None, progress=False, baseline=True)
    assert added == [0, 1, 2, 3] and calls == [i for i in range(20) if runner.SCHEDULE[i] in ("withheld", "multi_withheld")]
    assert "baseline=True" in (tmp_path / "s" / "suite_power.md").read_text()
    with pytest.raises(ValueError, match="unknown case kind.*valid: single"):
        runner.run_suite(20, 0, tmp_path / "x", progress=False, kinds=["withheld", "pairs"])
    assert not (tmp_path / "x").exists()


def test_a_second_suite_on_a_folder_in_use_is_refused(tmp_path, monkeypatch):

    seen = []

    def second_suite_meanwhile(spec, out_dir, baseline=False):
        with pytest.raises(ValueError, match="is in use by"):
            runner.run_suite(1, 0, out_dir, progress=False)
        seen.append(spec.index)
        raise KeyboardInterrupt  # stop the first suite here

    monkeypatch.setattr(runner, "run_case", second_suite_meanwhile)
    with pytest.raises(KeyboardInterrupt):
        runner.run_suite(1, 0, tmp_path / "s", progress=False)
    assert seen == [0] and not (tmp_path / "s").exists()  # the lock went with the first suite; nothing left


def test_cli_rerun_recording(tmp_path):
    from dr_bench.recording import read_recording

    path = tmp_path / "real.npz"
    write_transitions(path, data("mujoco", ["actuator_gain=0.7"]))
    out, rrd = tmp_path / "report.json", tmp_path / "diag.rrd"
    assert main(["diagnose", str(path), "--effects", "actuator_gain", "--out", str(out), "--rerun", str(rrd)]) == 0
    episodes = read_recording(rrd)
    roots = {e.root for e in episodes}
    assert roots == {"real", "sim_before", "sim_after"}
    real = next(e for e in episodes if e.root == "real")
    after = next(e for e in episodes if e.root == "sim_after" and e.episode == real.episode)
    before = next(e for e in episodes if e.root == "sim_before" and e.episode == real.episode)
    # the chosen effect brings the open-loop replay closer to the recorded trajectory
    err = lambda e: np.abs(e.qpos[:, 1:] - real.qpos[:, 1:]).mean()  # noqa: E731
    assert err(after) < err(before)
    assert not list(tmp_path.glob(".*tmp"))


def test_return_gap_with_a_policy(tmp_path):
    import gymnasium as gym

    from dr_bench.agents import make_agent

    env = gym.make("dr_bench/Hopper-v0", backend="mujoco")
    model = tmp_path / "policy.drb"
    make_agent("reinforce", env, seed=0).save(model)  # an untrained policy is enough for the plumbing
    env.close()
    real = collect("mujoco", "target", model, episodes=40, seed=0, deterministic=False)
    report = diagnose(real, "mujoco", "source", effects=["torso_mass"], policy=model,
                      config=DiagnosisConfig(fit_rows=200, horizon_starts=20, horizon_steps=(1, 2), return_episodes=4))
    validate_report(report)
    rg = report["return_gap"]
    assert set(rg) >= {"before", "after", "real", "sim_before", "sim_after"}
    assert rg["before"] >= 0 and rg["after"] >= 0


def test_mujoco_contacts_match_the_reference_loop():
    from backends.base import PhysicsBackend
    from backends.registry import make_backend

    real = data("mujoco")
    sim = make_backend("mujoco")
    for body in ("foot", "leg"):
        fast = sim.contacts(real.qpos[:300], real.qvel[:300], body)
        slow = PhysicsBackend.contacts(sim, real.qpos[:300], real.qvel[:300], body)
        np.testing.assert_array_equal(fast, slow)
        if body == "foot":
            assert 0.1 < fast.mean() < 0.9  # both phases occur
    sim.close()


# -------------------------------------------------------------------------------- typed report
def test_report_types_give_the_report_and_its_schema():
    import dataclasses
    from pathlib import Path

    from dr_bench.diagnosis import REPORT_SCHEMA, Report, run_diagnosis

    real = data("mujoco", ["actuator_gain=0.7"])
    diagnosis = run_diagnosis(real, "mujoco", "target", effects=["actuator_gain"], config=FAST)
    report = diagnosis.report
    assert isinstance(report, Report) and report.verdict.effects == ["actuator_gain"]
    as_dict = report.to_dict()
    assert json.loads(json.dumps(as_dict)) == as_dict  # JSON-able as it is
    assert list(as_dict) == [f.name for f in dataclasses.fields(Report) if getattr(report, f.name) is not None
                             or not f.metadata.get("omit_none")]
    assert "reason" not in as_dict["verdict"] and "return_gap_s" not in as_dict["timing"]  # absent, not null
    assert set(REPORT_SCHEMA["properties"]) == {f.name for f in dataclasses.fields(Report)}
    assert {"where", "horizon", "candidates", "verdict", "gap", "return_gap"} <= set(REPORT_SCHEMA["required"])
    assert REPORT_SCHEMA["properties"]["verdict"]["properties"]["status"]["enum"] == ["explained", "unexplained",
                                                                                      "no_gap"]
    assert diagnosis.context.held is not None and diagnosis.after_values == {
        "actuator_gain": report.verdict.params["actuator_gain"]}
    results = Path(__file__).resolve().parents[2] / "results"
    written = [results / "quickstart" / "diagnosis.json", *sorted((results / "diagnosis").glob("*gap*.json"))]
    for path in written:  # the reports the kit wrote still pass
        if path.is_file():
            validate_report(json.loads(path.read_text()))
    bad = copy.deepcopy(as_dict)
    bad["noise_floor"]["signals"]["vx"]["floor"] = "high"
    with pytest.raises(ValueError, match="noise_floor.signals.vx.floor must be a number"):
        validate_report(bad)


def test_phase_is_the_simulator_s_own_contacts(backend):
    from backends.registry import make_backend
    from dr_bench.diagnosis.context import Context
    from dr_bench.domain.parameters import TARGET

    real = data(backend)
    sim = make_backend(backend)
    try:
        ctx = Context.build(real, sim, TARGET, ["torso_mass"], FAST, 0)
        np.testing.assert_array_equal(ctx.stance, sim.contacts(ctx.data.qpos, ctx.data.qvel, "foot"))
        assert 0.1 < ctx.stance.mean() < 0.9 and np.array_equal(ctx.held_stance, ctx.stance[ctx.held])
    finally:
        sim.close()


def test_diagnosis_writes_a_simulator_fix_that_train_and_envs_read(tmp_path, capsys, backend):
    """report -> fix file -> an env whose parameters are the report's values, on both engines; a no-gap verdict
    writes the simulator unchanged and says so."""
    path = tmp_path / "real.npz"
    write_transitions(path, data(backend, ["torso_mass=2.53429174", "action_delay=1"], episodes=20))
    out, fix_path = tmp_path / "report.json", tmp_path / "fix.json"
    assert main(["diagnose", str(path), "--backend", backend, "--effects", "torso_mass,action_delay,actuator_gain",
                 "--out", str(out), "--write-domain", str(fix_path), "--quiet"]) == 0
    report, fix = json.loads(out.read_text()), json.loads(fix_path.read_text())
    assert fix["basis"] == report["verdict"]["status"] == "explained" and not fix["stand_in"]
    assert "simulator fix: " in capsys.readouterr().out
    params = report["verdict"]["params"]
    assert fix["domain"]["torso_mass"] == params["torso_mass"] and fix["domain"]["action_delay"] == 1
    low, high = fix["intervals"]["torso_mass"]
    assert low <= fix["domain"]["torso_mass"] <= high
    env = gym.make("dr_bench/Hopper-v0", backend=backend, domain=domain_arg(str(fix_path)))
    try:
        env.reset(seed=0)
        assert env.unwrapped.domain.torso_mass == params["torso_mass"]
        assert env.unwrapped.domain.action_delay == 1
    finally:
        env.close()
    clean = tmp_path / "clean.npz"
    write_transitions(clean, data(backend))
    assert main(["diagnose", str(clean), "--backend", backend, "--effects", "torso_mass", "--out",
                 str(tmp_path / "clean.json"), "--write-domain", str(tmp_path / "same.json"), "--quiet"]) == 0
    same = json.loads((tmp_path / "same.json").read_text())
    assert same["effects"] == [] and same["domain"] == json.loads((tmp_path / "clean.json").read_text())["simulator"]["domain"]
    assert "simulator fix: none" in capsys.readouterr().out
    assert main(["diagnose", str(clean), "--out", str(tmp_path / "r.json"), "--write-domain",
                 str(tmp_path / "r.json")]) == 2  # one file cannot be both


def test_states_no_hopper_reaches_are_refused_in_one_line_and_leave_no_engine_log(tmp_path, monkeypatch, capsys):
    # states of 1e300 once ran: the engine warned at every step, wrote MUJOCO_LOG.TXT and answered no_gap
    real = data("mujoco", episodes=30)
    wild = dataclasses.replace(real, qpos=real.qpos * 1e300, next_qpos=real.next_qpos * 1e300)
    with pytest.raises(ValueError, match="too wild to identify anything: qpos holds"):
        diagnose(wild, "mujoco", "source", config=FAST)
    write_transitions(tmp_path / "wild.npz", wild)
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(["diagnose", "wild.npz", "--domain", "source", "--quiet", "--out", "r.json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "qpos holds" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wild.npz"]


def test_a_short_case_that_falls_within_steps_is_collected_again_until_it_splits(backend):
    # a heavy torso on motors at three times their gear: 30 smooth-policy episodes end within about 10 steps
    spec = CaseSpec(index=0, seed=14734451, kind="pair", backend=backend, exclude=[], noise=0.0, obs_only=False,
                    short=True, near_limit=False, effects={"torso_mass": 10.0, "actuator_gain": 3.0})
    first = collect(backend, "target", "smooth", episodes=30, seed=spec.seed % 100_000, effects=spec.effects)
    data = case_data(spec)
    split_episodes(prepare(data), spec.seed)  # what failed on the first 30 episodes alone
    episodes = data.episode_bounds()
    if len(episodes) > 30:  # the first 30 episodes are the same: their seeds are kept
        np.testing.assert_array_equal(data.actions[:len(first)], first.actions)
    else:  # data that split are never made again
        np.testing.assert_array_equal(data.actions, first.actions)


def test_a_case_the_kit_refuses_is_recorded_and_the_suite_goes_on(tmp_path, monkeypatch):
    calls = []

    def fake(spec, out_dir, baseline=False):
        calls.append(spec.index)
        if spec.index == 1:
            raise DataError("too short to split into fitting and held-out parts: 309 transitions")
        report = {"verdict": {"status": "no_gap", "effects": [], "params": {}, "explained": 0.0}, "candidates": []}
        result = {"spec": runner.asdict(spec), "transitions": 100, "score": {**runner.score_case(spec, report),
                                                                            "visibility": {}},
                  "data_seconds": 0.0, "diagnosis_seconds": 0.1, "report": report}
        runner.atomic_write_json(out_dir / "cases" / f"{spec.name}.json", result)
        return result

    monkeypatch.setattr(runner, "run_case", fake)
    summary = runner.run_suite(3, 0, tmp_path / "s", results_dir=None, progress=False)
    assert calls == [0, 1, 2] and summary["cases"] == 2
    assert summary["refused"] == {"1": "too short to split into fitting and held-out parts: 309 transitions"}
    assert "case 1: too short to split" in (tmp_path / "s" / "suite.md").read_text()
    assert [row.split(",")[0] for row in (tmp_path / "s" / "suite_cases.csv").read_text().splitlines()[1:]] == ["0", "2"]
    calls.clear()
    runner.run_suite(3, 0, tmp_path / "s", results_dir=None, progress=False)  # resumed: nothing made again
    assert calls == []


def test_a_fault_of_the_kit_stops_the_suite_instead_of_being_scored_as_a_refusal(tmp_path, monkeypatch):
    def fault(spec, out_dir, baseline=False):
        raise ValueError("effect foot_mass must be in [0.3, 15.0] kg, got 20.48")  # a bug's error, not the data's

    monkeypatch.setattr(runner, "run_case", fault)
    with pytest.raises(ValueError, match="foot_mass"):
        runner.run_suite(2, 0, tmp_path / "s", results_dir=None, progress=False)
    assert not list((tmp_path / "s" / "cases").glob("*.json"))  # nothing recorded as if the case were refused


def test_a_case_sized_with_other_settings_is_made_again_on_resume(tmp_path, monkeypatch):
    calls = []

    def fake(spec, out_dir, baseline=False):
        calls.append(spec.index)
        report = {"verdict": {"status": "no_gap", "effects": [], "params": {}, "explained": 0.0}, "candidates": []}
        result = {"spec": runner.asdict(spec), "transitions": 100, "strength": {"settings": runner.sizing_settings()},
                  "score": {**runner.score_case(spec, report), "visibility": {}}, "data_seconds": 0.0,
                  "diagnosis_seconds": 0.1, "report": report}
        runner.atomic_write_json(out_dir / "cases" / f"{spec.name}.json", result)
        return result

    monkeypatch.setattr(runner, "run_case", fake)
    runner.run_suite(2, 0, tmp_path / "s", results_dir=None, progress=False)
    first = tmp_path / "s" / "cases" / "case_0001.json"
    case = json.loads(first.read_text())
    case["strength"]["settings"] = {**case["strength"]["settings"], "bound_margin": 0.0}  # sized before the margin
    first.write_text(json.dumps(case))
    calls.clear()
    runner.run_suite(2, 0, tmp_path / "s", results_dir=None, progress=False)
    assert calls == [1]  # case 0, sized as today, is kept

