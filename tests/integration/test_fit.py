"""The fitter: a residual met again (the same domain) is not replayed again, and the joint Gauss-Newton fit
of a set (its Jacobian carried by Broyden updates) recovers two effects at once."""

from __future__ import annotations

import numpy as np
import pytest

from dr_bench.diagnosis import DiagnosisConfig
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import Fitter
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import TARGET
from dr_bench.rollout.collection import collect
from dr_bench.rollout.replay import make_simulator

TRUTH = {"torso_mass": 4.3, "joint_armature": 1.6}


@pytest.fixture
def fitter(backend):
    real = collect(backend, "target", "smooth", episodes=24, seed=3,
                   effects=[f"{name}={value}" for name, value in TRUTH.items()])
    sim = make_simulator(backend)
    try:
        ctx = Context.build(real, sim, TARGET, list(TRUTH), DiagnosisConfig(), seed=0)
        yield Fitter(ctx.replayer, ctx.data, ctx.domain, np.sort(ctx.fit_rows[:400]))
    finally:
        sim.close()


def test_a_residual_met_again_is_not_replayed(fitter):
    first = fitter.residual({"torso_mass": 4.0})
    replays = fitter.evals
    again = fitter.residual({"torso_mass": 4.0, "observation_noise": 0.01})  # noise is not replayed
    assert fitter.evals == replays and again is first
    assert not first.flags.writeable  # a kept residual cannot be changed by whoever holds it
    other = fitter.residual({"torso_mass": 4.1})
    assert fitter.evals == replays + 1 and not np.array_equal(other, first)
    assert fitter.loss(fitter.residual({})) > fitter.loss(fitter.residual(TRUTH))


def test_an_effect_held_at_the_base_value_is_the_same_replay(fitter):
    first = fitter.residual({"torso_mass": 4.0})
    replays = fitter.evals
    armature = EFFECTS["joint_armature"].value_in(fitter.base)
    again = fitter.residual({"torso_mass": 4.0, "joint_armature": armature})  # what a set's fit meets again
    assert fitter.evals == replays and again is first
    fitter.residual({"torso_mass": 4.0, "joint_armature": armature * 1.5})
    assert fitter.evals == replays + 1


def test_a_set_is_fitted_jointly_to_both_effects(fitter):
    single = fitter.fit_single("torso_mass")
    joint = fitter.fit_set(single, ("joint_armature",))
    assert joint.effects == ("torso_mass", "joint_armature")
    for name, value in TRUTH.items():
        assert joint.values[name] == pytest.approx(value, rel=0.02), (name, joint.values)
    assert joint.fit_loss < single.fit_loss
