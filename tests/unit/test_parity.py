"""Parity of the two engines: the armature emulation makes PyBullet follow MuJoCo early on."""

from __future__ import annotations

import numpy as np

from dr_bench.experiments.parity import action_sequences, compare_engines, open_loop_rollout
from dr_bench.envs.hopper import HopperEnv

# Largest qpos difference (m or rad) over the first 10 env steps (0.08 s) under a constant action.
# Measured (README, "Parity"): 0.016 for [0.5, 0.5, 0.5] and 0.044 for [-1, 1, -1] (full torque), against
# 0.56 and 2.6 without armature emulation. 0.06 leaves room for solver differences across platforms and
# stays ten times below the unemulated gap, so the test fails if the emulation stops working.
FIRST_10_STEPS_TOLERANCE = 0.06


def test_first_10_steps_agree_with_armature_emulated():
    report = compare_engines(steps=10)
    for name in ("constant_half", "constant_mixed"):
        diff = report.sequences[name]["difference"]
        assert diff["pybullet"]["qpos_max_first_10"] < FIRST_10_STEPS_TOLERANCE
        assert diff["pybullet_no_armature"]["qpos_max_first_10"] > 5 * FIRST_10_STEPS_TOLERANCE


def test_report_shape():
    report = compare_engines(steps=12).as_dict()
    assert set(report["sequences"]) == set(action_sequences(12))
    entry = report["sequences"]["zero"]
    assert set(entry["first_unhealthy"]) == {"mujoco", "pybullet", "pybullet_no_armature"}
    assert len(entry["difference"]["pybullet"]["qpos_max_per_step"]) == 12


def test_open_loop_rollout_is_exact_start(backend):
    env = HopperEnv(backend=backend, reset_noise_scale=0.0, terminate_when_unhealthy=False)
    rollout = open_loop_rollout(env, np.tile([-1.0, 1.0, -1.0], (30, 1)))
    assert rollout.qpos.shape == (30, 6)
    assert rollout.first_unhealthy is not None and rollout.first_unhealthy < 30
    env.close()
