"""A case's true effects measured by how much they move the data (the suite's difficulty column)."""

from __future__ import annotations

import json
from dataclasses import asdict, replace

import pytest

from dr_bench.diagnosis import suite
from dr_bench.diagnosis.suite import runner
from dr_bench.diagnosis.suite.cases import CaseSpec, case_data
from dr_bench.diagnosis.suite.strength import size_case
from dr_bench.io import atomic_write_json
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
        spec = suite.make_case_by_size(index, 0)
        report = {"verdict": {"status": "no_gap", "effects": [], "params": {}, "explained": 0.0}, "candidates": []}
        score = {**suite.score_case(spec, report), "visibility": {"x": weakest}}
        results.append({"spec": asdict(spec), "transitions": 100, "score": score, "diagnosis_seconds": 0.1})
    rows = suite.case_rows(results)
    assert [r["weakest_visibility"] for r in rows] == [0.01, 5.0, ""]
    summary = suite.summarize(results, 0)
    assert summary["by_condition"]["weakest effect < 0.1 floor"]["cases"] == 1
    goals = summary["goals"]
    engines = [f"verdict right, {engine}" for engine in suite.CASE_ENGINES]
    assert [sum(goals[subset][g][1] for g in engines) for subset in goals] == [3, 2, 2, 2]  # 0.01 is below every share
    assert goals["every effect >= 0.03 floor"] == goals["every effect >= 0.1 floor"]
    assert all(k == 0 for subset in goals.values() for k, _ in subset.values())  # no_gap is wrong for all three


def test_a_resumed_suite_adds_visibility_to_older_case_files(backend, tmp_path, monkeypatch):
    """A case file from before visibility was recorded gets it on resume, without a new diagnosis."""
    singles = [spec for spec in (suite.make_case_by_size(i, 0) for i in range(10)) if spec.kind == "single"]
    spec = next(s for s in singles if s.backend == backend and "observation_noise" not in s.effects)
    (name, value), = spec.effects.items()
    real = collect(backend, "target", "smooth", episodes=4, seed=1, effects=[f"{name}={value}"])
    report = {"verdict": {"status": "no_gap", "effects": [], "params": {}, "explained": 0.0}, "candidates": [],
              "noise_floor": {"total": 1e-3}}
    folder = tmp_path / "suite"
    for earlier in singles[:singles.index(spec) + 1]:  # the others are finished, visibility and all
        score = suite.score_case(earlier, report) | ({} if earlier is spec else {"visibility": {}})
        atomic_write_json(folder / "cases" / f"{earlier.name}.json",
                          {"spec": asdict(earlier), "transitions": len(real), "score": score,
                           "diagnosis_seconds": 0.1, "report": report})
    monkeypatch.setattr(runner, "run_case", lambda *args: pytest.fail("a finished case was diagnosed again"))
    monkeypatch.setattr(runner, "case_data", lambda s: real)  # the case's own data, made smaller
    runner.run_suite(spec.index + 1, 0, folder, progress=False, kinds=["single"], drawing="size")
    saved = json.loads((folder / "cases" / f"{spec.name}.json").read_text())
    sim = make_simulator(backend)
    try:
        moved = one_step_visibility(real, sim, TARGET, {name: value})[name]
    finally:
        sim.close()
    assert moved > 0 and saved["score"]["visibility"] == {name: pytest.approx(moved / 1e-3, rel=1e-9)}
    assert "git" in saved["visibility_provenance"]
    assert "weakest_visibility" in (folder / "suite_cases.csv").read_text()
    assert "Visibility added to older case files at: " in (folder / "suite.md").read_text()

    monkeypatch.setattr(runner, "case_data", lambda s: pytest.fail("visibility computed twice"))
    runner.run_suite(spec.index + 1, 0, folder, progress=False, kinds=["single"], drawing="size")  # nothing left to do

    del saved["score"]["visibility"]
    atomic_write_json(folder / "cases" / f"{spec.name}.json", {**saved, "transitions": len(real) + 1})
    monkeypatch.setattr(runner, "case_data", lambda s: real)
    with pytest.raises(ValueError, match=f"{spec.name}: its data now have {len(real)} transitions"):
        runner.run_suite(spec.index + 1, 0, folder, progress=False, kinds=["single"], drawing="size")


@pytest.mark.slow
def test_a_case_is_sized_towards_its_target_lambda_and_records_what_it_measured(backend):

    base = CaseSpec(0, 5, "single", backend, {"torso_mass": 4.2}, [], 0.02, False, True, False)
    weak, weak_record = size_case(replace(base, target_lambdas={"torso_mass": 3.0}), case_data)
    strong, strong_record = size_case(replace(base, target_lambdas={"torso_mass": 60.0}), case_data)
    weak_mass, strong_mass = weak.effects["torso_mass"], strong.effects["torso_mass"]
    assert TARGET.torso_mass < weak_mass < strong_mass  # the direction kept, the stronger target larger
    assert weak_record["lambda"]["torso_mass"] < strong_record["lambda"]["torso_mass"]
    assert 3.0 / 4 < weak_record["weakest_lambda"] < 3.0 * 4
    assert weak_record["drawn"] == {"torso_mass": 4.2} and weak_record["rounds"] >= 1
    # without sensor noise lambda is the change's consistency, not its size: nothing is resized
    clean, record = size_case(replace(base, noise=0.0, target_lambdas={"torso_mass": 3.0}), case_data)
    assert clean.effects == base.effects and record["rounds"] == 0 and record["lambda"]["torso_mass"] > 0
