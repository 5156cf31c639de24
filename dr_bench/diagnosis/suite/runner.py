"""Running a suite: each case made, diagnosed and scored once (a JSON file under ``DIR/cases``), resumed
where it stopped, and the tables written from every finished case."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dr_bench.diagnosis.baseline import joint_fit_baseline
from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.core import diagnose
from dr_bench.diagnosis.power import oracle_power, reading_lambda, report_alpha
from dr_bench.diagnosis.suite.cases import (SCHEDULE, WITHHELD, CaseSpec, case_data, make_case, score_case,
                                            true_value)
from dr_bench.diagnosis.suite.strength import size_case, sizing_settings
from dr_bench.diagnosis.suite.case_tables import BESIDE_FILE, REFUSED, beside_table, summarize, write_tables
from dr_bench.diagnosis.visibility import floor_shares
from dr_bench.domain.parameters import TARGET
from dr_bench.errors import DataError
from dr_bench.io import atomic_write_json, locked_folder
from dr_bench.provenance import provenance
from dr_bench.rollout.replay import make_simulator
from dr_bench.transitions.npz import Transitions


def run_case(spec: CaseSpec, out_dir: Path, baseline: bool = False) -> dict[str, Any]:
    """Make, diagnose and score one case (``baseline``: and the joint-fit baseline); written to
    ``out_dir/cases/<name>.json``."""
    t0 = time.perf_counter()
    sized, strength = size_case(spec, case_data)
    real = case_data(sized)
    t_data = time.perf_counter() - t0
    t1 = time.perf_counter()
    report = diagnose(real, spec.backend, "target", exclude=spec.exclude or None,
                      backend_options=spec.backend_options, seed=spec.seed)
    t_diag = time.perf_counter() - t1
    score = score_case(sized, report, strength["lambda"], stand_in_lambda(sized, real, report))
    score["visibility"] = case_visibility(sized, real, report["noise_floor"]["total"])
    weakest = strength["weakest_lambda"]  # None without a replayed effect
    score["oracle_power"] = None if weakest is None else oracle_power(weakest, report_alpha(DiagnosisConfig().z))
    result = {"spec": asdict(spec), "effects": sized.effects, "strength": strength, "transitions": len(real),
              "score": score, "data_seconds": t_data, "diagnosis_seconds": t_diag,
              "report": {k: report[k] for k in ("verdict", "candidates", "gap", "timing", "noise_floor",
                                                "carrying_signals", "stand_in", "detected_by", "selection")}}
    result["report"]["multistep"] = report.get("multistep")
    result["provenance"] = provenance()  # a resumed suite may span commits: the summary counts them
    result["report"]["candidates"] = report["candidates"][:5]
    if baseline:
        result["baseline"] = baseline_score(sized, real, strength["lambda"])
    atomic_write_json(out_dir / "cases" / f"{spec.name}.json", result)
    return result


def refused_case(spec: CaseSpec, out_dir: Path, error: DataError) -> dict[str, Any]:
    """The record of a case the kit refused (its one-line error), written as a finished case: the tables
    count it apart, and a resumed suite does not make it again."""
    result = {"spec": asdict(spec), REFUSED: str(error), "provenance": provenance()}
    atomic_write_json(out_dir / "cases" / f"{spec.name}.json", result)
    return result


def baseline_score(sized: CaseSpec, real: Transitions, lambdas: dict[str, float]) -> dict[str, Any]:
    """The joint-fit baseline (:mod:`dr_bench.diagnosis.baseline`) on a case's data, scored as the kit is."""
    t0 = time.perf_counter()
    report = joint_fit_baseline(real, sized.backend, "target", exclude=sized.exclude or None,
                                backend_options=sized.backend_options, seed=sized.seed)
    return {**score_case(sized, report, lambdas, stand_in_lambda(sized, real, report)),
            "seconds": time.perf_counter() - t0, "replayed_transitions": report["replayed_transitions"]}


def stand_in_lambda(sized: CaseSpec, real: Transitions, report: dict[str, Any]) -> float | None:
    """On a withheld case the report explained: lambda of its named set, as fitted, against the truth
    (:func:`dr_bench.diagnosis.power.reading_lambda`); None on any other."""
    verdict = report["verdict"]
    if sized.kind not in WITHHELD or verdict["status"] != "explained":
        return None
    named = verdict.get("params") or next(c["params"] for c in report["candidates"]
                                          if c["effects"] == verdict["effects"])
    sim = make_simulator(sized.backend, sized.backend_options)
    try:
        return reading_lambda(real, sim, TARGET, sized.effects, named, seed=sized.seed)
    finally:
        sim.close()


def add_baseline(spec: CaseSpec, result: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    """A finished case given the baseline's score, its data made again (seeded)."""
    sized, real = _data_again(spec, result)
    result["baseline"] = baseline_score(sized, real, (result.get("strength") or {}).get("lambda") or {})
    result["baseline_provenance"] = provenance()
    atomic_write_json(out_dir / "cases" / f"{spec.name}.json", result)
    return result


def _data_again(spec: CaseSpec, result: dict[str, Any]) -> tuple[CaseSpec, Transitions]:
    """A finished case's spec with the effects it was run with (as sized) and its data made again; a
    ValueError if they no longer match the case file's."""
    sized = replace(spec, effects=result.get("effects", spec.effects))
    real = case_data(sized)
    if len(real) != result["transitions"]:
        raise ValueError(f"{spec.name}: its data now have {len(real)} transitions, the case file "
                         f"{result['transitions']}; rerun the case (delete its file)")
    return sized, real


def case_visibility(spec: CaseSpec, real: Transitions, floor: float) -> dict[str, float | None]:
    """How much each of the case's true effects moves its data, as a share of the diagnosis' noise floor."""
    return floor_shares(real, spec.backend, spec.backend_options, TARGET,
                        {n: true_value(spec, n) for n in spec.effects}, floor)


def add_visibility(spec: CaseSpec, result: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    """A case file from before the suite recorded visibility, given it without a new diagnosis: the
    case's data are made again (they are seeded) and the report's noise floor is used. The commit that
    added it is recorded beside the diagnosis' own."""
    sized, real = _data_again(spec, result)
    result["score"]["visibility"] = case_visibility(sized, real, result["report"]["noise_floor"]["total"])
    result["visibility_provenance"] = provenance()
    atomic_write_json(out_dir / "cases" / f"{spec.name}.json", result)
    return result


def check_kinds(kinds: Sequence[str] | None) -> None:
    """ValueError naming the valid kinds if ``kinds`` has another."""
    unknown = sorted(set(kinds or ()) - set(SCHEDULE))
    if unknown:
        raise ValueError(f"unknown case kind(s) {', '.join(unknown)}; valid: {', '.join(dict.fromkeys(SCHEDULE))}")


def run_suite(cases: int, seed: int, out_dir: str | Path, results_dir: str | Path | None = None,
              progress: bool = True, on_case: Callable[[dict[str, Any]], None] | None = None,
              kinds: Sequence[str] | None = None, drawing: str = "strength", baseline: bool = False,
              beside: str | Path | None = None, command: str | None = None) -> dict[str, Any]:
    """Run (or resume) ``cases`` cases of suite ``seed``, drawn by ``drawing`` (:func:`.cases.make_case`);
    write the tables; return the summary. ``baseline``: also score the joint-fit baseline on every case (a
    finished case without it gets it, its data made again).
    ``kinds``: only the cases of these kinds among the first ``cases`` (the same cases as in the whole
    suite: after a change that only one path of the verdict takes, rerun the cases that take it).
    ``beside``: the folder of another suite (the development seed's), whose binned rates go beside these in
    ``suite_beside.md``. ``command``: what made the suite, which its tables name (the command line; default:
    this call's arguments)."""
    if cases < 1:
        raise ValueError(f"cases must be >= 1, got {cases}")
    check_kinds(kinds)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"suite output {out_dir} exists and is not a folder")
    with locked_folder(out_dir):  # a second suite on this folder is refused, naming this one
        if command is None:
            command = (f"run_suite(cases={cases}, seed={seed}, out_dir={str(out_dir)!r}, kinds={kinds!r}, "
                       f"drawing={drawing!r}, baseline={baseline}, beside={beside!r})")
        return _run_suite(cases, seed, out_dir, results_dir, progress, on_case, kinds, drawing, baseline, beside,
                          command)


def _resume(specs: list[CaseSpec], out_dir: Path, baseline: bool
            ) -> tuple[list[dict[str, Any]], list[tuple[CaseSpec, dict[str, Any] | None]]]:
    """The cases already finished, and those to do: each with its finished file when it only lacks the
    visibility or the baseline, or None (the whole case)."""
    results: list[dict[str, Any]] = []
    todo: list[tuple[CaseSpec, dict[str, Any] | None]] = []
    for spec in specs:
        path = out_dir / "cases" / f"{spec.name}.json"
        if path.is_file():
            try:
                done = json.loads(path.read_text())
                same_spec = {"target_lambdas": {}, **done.get("spec", {})} == asdict(spec)  # older files lack it
                if same_spec and _sized_alike(done):
                    if REFUSED in done or ("visibility" in done["score"] and (not baseline or "baseline" in done)):
                        results.append(done)
                    else:
                        todo.append((spec, done))
                    continue
            except json.JSONDecodeError:
                pass
        todo.append((spec, None))
    return results, todo


def _sized_alike(done: dict[str, Any]) -> bool:
    """Whether a finished case was sized with today's settings (a file that does not record them was written
    before they were recorded and is taken as it is)."""
    recorded = (done.get("strength") or {}).get("settings")
    return recorded is None or recorded == sizing_settings()


def _run_suite(cases: int, seed: int, out_dir: Path, results_dir: str | Path | None, progress: bool,
               on_case: Callable[[dict[str, Any]], None] | None, kinds: Sequence[str] | None,
               drawing: str, baseline: bool, beside: str | Path | None, command: str) -> dict[str, Any]:
    specs = [spec for spec in (make_case(i, seed, drawing) for i in range(cases)) if not kinds or spec.kind in kinds]
    results, todo = _resume(specs, out_dir, baseline)
    bar = tqdm(todo, disable=not progress, desc=f"diagnose-suite ({len(results)} done)", unit="case")
    for spec, done in bar:
        missing = "" if done is None else "visibility" if "visibility" not in done["score"] else "baseline"
        bar.set_postfix_str(f"{spec.name} {spec.kind} {spec.backend} {missing}".rstrip())
        if done is None:
            try:
                result = run_case(spec, out_dir, baseline)
            except DataError as exc:  # data the kit refuses (too short to split, ...): the suite goes on
                result = refused_case(spec, out_dir, exc)
        else:
            result = add_visibility(spec, done, out_dir) if missing == "visibility" else done
            if baseline and "baseline" not in result:
                result = add_baseline(spec, result, out_dir)
        results.append(result)
        if on_case:
            on_case(result)
    results.sort(key=lambda r: r["spec"]["index"])
    summary = summarize(results, seed, drawing)
    extra = {BESIDE_FILE: beside_table(summary, Path(beside), command)} if beside is not None else {}
    write_tables(results, summary, out_dir, command, extra)
    if results_dir is not None and Path(results_dir).resolve() != out_dir.resolve():
        write_tables(results, summary, Path(results_dir), command, extra)
    return summary
