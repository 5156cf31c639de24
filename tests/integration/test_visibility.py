"""A case's true effects measured by how much they move the data (the suite's difficulty column)."""

from __future__ import annotations

import pytest

from dr_bench.diagnosis import suite
from dr_bench.diagnosis.visibility import floor_shares, one_step_visibility
from dr_bench.domain.parameters import TARGET
from dr_bench.rollout.collection import collect
from dr_bench.rollout.replay import make_simulator


def test_each_effect_s_share_of_the_data(backend):
    effects = {"torso_mass": 4.3, "ground_friction": 0.4, "observation_noise": 0.01}
    real = collect(backend, "target", "smooth", episodes=8, seed=2,
                   effects=[f"{n}={v}" for n, v in effects.items() if n != "observation_noise"])
    sim = make_simulator(backend)
    try:
        moved = one_step_visibility(real, sim, TARGET, effects)
        at_base = one_step_visibility(real, sim, TARGET, {"torso_mass": TARGET.torso_mass})
    finally:
        sim.close()
    assert set(moved) == {"torso_mass", "ground_friction"}  # the noise is not in the dynamics
    assert moved["torso_mass"] > 1e-4 and moved["ground_friction"] > 0
    assert at_base == {"torso_mass": 0.0}
    shares = floor_shares(real, backend, {}, TARGET, effects, floor=2 * moved["torso_mass"])
    assert shares["torso_mass"] == pytest.approx(0.5, rel=1e-9)  # a fresh simulator replays alike
    assert floor_shares(real, backend, {}, TARGET, {"torso_mass": 4.3}, floor=0.0) == {"torso_mass": None}


def test_the_tables_count_weak_cases_apart():
    results = []
    for index, weakest in ((0, 0.01), (2, 5.0), (4, None)):
        spec = suite.make_case(index, 0)
        report = {"verdict": {"status": "no_gap", "effects": [], "params": {}, "explained": 0.0}, "candidates": []}
        score = {**suite.score_case(spec, report), "visibility": {"x": weakest}}
        results.append({"spec": suite.asdict(spec), "transitions": 100, "score": score, "diagnosis_seconds": 0.1})
    rows = suite.case_rows(results)
    assert [r["weakest_visibility"] for r in rows] == [0.01, 5.0, ""]
    assert suite.summarize(results, 0)["by_condition"]["weakest effect < 0.1 floor"]["cases"] == 1
