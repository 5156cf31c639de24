"""The suite's baseline (:mod:`dr_bench.diagnosis.baseline`): clean data show no gap, a heavier torso is named
with an interval that covers it (and is read despite the common scaling of the masses, damping, armature and
gain), excluded effects are never named, and the suite scores its report as it scores the kit's."""

from __future__ import annotations

import pytest

from dr_bench.diagnosis.baseline import joint_fit_baseline
from dr_bench.diagnosis.suite.cases import CaseSpec, score_case
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import TARGET
from dr_bench.rollout.collection import collect

TORSO = 1.3 * EFFECTS["torso_mass"].value_in(TARGET)  # kg: the torso 30 % heavier


def _spec(backend: str, kind: str, effects: dict, exclude: list[str] | None = None) -> CaseSpec:
    return CaseSpec(0, 0, kind, backend, effects, exclude or [], 0.0, False, True, False)


@pytest.mark.slow
def test_clean_data_show_no_gap(backend):
    real = collect(backend, "target", "smooth", episodes=30, seed=5)
    report = joint_fit_baseline(real, backend)
    assert report["verdict"] == {"status": "no_gap", "effects": [], "explained": 0.0}
    assert report["delay"]["best"] == 0 and not report["delay"]["present"]
    assert set(report["delay"]["fit_loss"]) >= {"0", "1", "2"}  # the delay profile walked past the nominal
    for name, (low, high) in report["intervals"].items():
        assert low <= EFFECTS[name].value_in(TARGET) <= high, (name, low, high)
    assert "observation_noise" not in report["values"]
    assert report["replayed_transitions"] > 0
    assert score_case(_spec(backend, "clean", {}), report)["correct"]


@pytest.mark.slow
def test_a_heavier_torso_is_named_with_an_interval_covering_it(backend):
    real = collect(backend, "target", "smooth", episodes=40, seed=11, effects={"torso_mass": TORSO})
    report = joint_fit_baseline(real, backend)
    assert report["verdict"]["status"] == "explained"
    assert report["verdict"]["effects"] == ["torso_mass"]
    low, high = report["intervals"]["torso_mass"]
    assert low <= TORSO <= high and low > EFFECTS["torso_mass"].value_in(TARGET)
    assert report["scale_gauge"]["held"] != "torso_mass"  # the common scaling is read out of the others
    top = report["candidates"][0]
    assert top["effects"] == ["torso_mass"] and top["explained"] > 0.99
    assert set(report["candidates"][1]["effects"]) == set(EFFECTS) - {"observation_noise"}  # the whole library
    scores = score_case(_spec(backend, "single", {"torso_mass": TORSO}), report)
    assert scores["correct"] and scores["top1"] and scores["param_error"] < 0.01


@pytest.mark.slow
def test_excluded_effects_are_never_named(backend):
    real = collect(backend, "target", "smooth", episodes=30, seed=11, effects={"torso_mass": TORSO})
    excluded = ["torso_mass", "action_delay"]
    report = joint_fit_baseline(real, backend, exclude=excluded)
    assert not set(excluded) & set(report["library"])
    assert not set(excluded) & set(report["values"]) and not set(excluded) & set(report["intervals"])
    assert not set(excluded) & set(report["verdict"]["effects"])
    assert all(not set(excluded) & set(c["effects"]) for c in report["candidates"])
    assert list(report["delay"]["fit_loss"]) == ["0"]  # no delay profile: the delay stays the simulator's
    # no 'unexplained': the withheld torso's stand-in (the other members of the common scaling) is named
    assert report["verdict"]["status"] == "explained"
    assert {"thigh_mass", "leg_mass", "foot_mass"} <= set(report["verdict"]["effects"])
    assert report["scale_gauge"] is None  # the excluded torso pins the scale
    assert score_case(_spec(backend, "withheld", {"torso_mass": TORSO}, excluded), report)["false_verdict"]
