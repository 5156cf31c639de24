"""The suite's tables: one row per case (``suite_cases.csv``) and rates by kind, effect, noise level and
condition (``suite.md``, ``suite_summary.csv``, ``suite_summary.json``)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.diagnosis.suite.cases import CASE_ENGINES, IN_LIBRARY, NOISE_LEVELS, SCHEDULE, WEAK, WITHHELD
from dr_bench.diagnosis.suite.power_tables import (baseline_comparison, baseline_markdown, beside_markdown,
                                                   power_figure, power_markdown, power_summary)
from dr_bench.domain.effects import EFFECTS
from dr_bench.io import atomic_write_json, atomic_write_text, written_together


#: the key of a case file whose case the kit refused (its one-line error): counted apart, in no table row
REFUSED = "refused"


def case_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per scored case (refused ones have none)."""
    rows = []
    for r in results:
        if REFUSED in r:
            continue
        spec, score = r["spec"], r["score"]
        rows.append({
            "case": spec["index"], "kind": spec["kind"], "backend": spec["backend"],
            "effects": "+".join(f"{n}={value:.4g}"
                                for n, value in r.get("effects", spec["effects"]).items()),  # as sized
            "exclude": "+".join(spec["exclude"]), "noise": spec["noise"], "obs_only": spec["obs_only"],
            "short": spec["short"], "near_limit": spec["near_limit"], "transitions": r["transitions"],
            "status": score["status"], "verdict": score["verdict_effects"], "top": score["top"],
            "top_explained": score["top_explained"], "top1": score.get("top1", ""),
            "correct": score["correct"], "false_verdict": score.get("false_verdict", ""),
            "missed": score.get("missed", False), "param_error": score.get("param_error", ""),
            "shrinkage": score.get("shrinkage", ""), "seconds": r["diagnosis_seconds"],
            "weakest_visibility": min((v for v in score.get("visibility", {}).values() if v is not None), default=""),
            "weakest_lambda": _blank((r.get("strength") or {}).get("weakest_lambda")),
            "oracle_power": _blank(score.get("oracle_power")), "below_limit": score.get("below_limit", False),
            "stand_in_lambda": _blank(score.get("stand_in_lambda")),
            **_baseline_columns(r.get("baseline")),
        })
    return rows


def _baseline_columns(baseline: dict[str, Any] | None) -> dict[str, Any]:
    """The joint-fit baseline's verdict on the case (blank where it was not run)."""
    baseline = baseline or {}
    return {"baseline_status": baseline.get("status", ""), "baseline_verdict": baseline.get("verdict_effects", ""),
            "baseline_correct": baseline.get("correct", ""), "baseline_false_verdict": baseline.get("false_verdict", "")}


def _blank(value: float | None) -> float | str:
    return "" if value is None else value


def _rate(values: list[bool]) -> float:
    return float(np.mean(values)) if values else float("nan")


def _median(values: list[float]) -> float:
    values = [v for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return float(np.median(values)) if values else float("nan")


def _group(rows: list[dict[str, Any]]) -> dict[str, Any]:
    lib = [r for r in rows if r["kind"] in IN_LIBRARY]
    withheld = [r for r in rows if r["kind"] in WITHHELD and not r["below_limit"]]  # too weak: apart
    clean = [r for r in rows if r["kind"] == "clean"]
    return {
        "cases": len(rows),
        "in_library": len(lib),
        "top1": _rate([bool(r["top1"]) for r in lib]),
        "verdict_correct": _rate([bool(r["correct"]) for r in lib]),
        "param_error_median": _median([r["param_error"] for r in lib]),
        "param_error_under_10pct": _rate([isinstance(r["param_error"], float) and r["param_error"] < 0.1
                                          for r in lib]),
        "shrinkage_median": _median([r["shrinkage"] for r in lib]),
        "missed_in_library": _rate([bool(r["missed"]) for r in lib]),
        "withheld": len(withheld),
        "withheld_false_rate": _rate([bool(r["false_verdict"]) for r in withheld]),
        "withheld_missed": _rate([bool(r["missed"]) for r in withheld]),
        "clean": len(clean),
        "clean_false_rate": _rate([not r["correct"] for r in clean]),
        "seconds_mean": float(np.mean([r["seconds"] for r in rows])) if rows else float("nan"),
    }


#: the issue's goals, each a count over the rows it names: (title, rows it counts, what it counts)
GOALS: tuple[tuple[str, Callable[[dict[str, Any]], bool], str], ...] = (
    ("verdict right, noise <= 2 %", lambda r: r["noise"] <= 0.02, "correct"),
    ("verdict right, noise 5 %", lambda r: r["noise"] == 0.05, "correct"),
    ("effect set named, in-library, noise <= 2 %", lambda r: r["kind"] in IN_LIBRARY and r["noise"] <= 0.02,
     "correct"),
    ("false verdict, withheld and clean", lambda r: r["kind"] not in IN_LIBRARY and not r["below_limit"],
     "false_verdict"),
    *((f"verdict right, {engine}", lambda r, e=engine: r["backend"] == e, "correct") for engine in CASE_ENGINES),
)
#: the goals are also counted on the cases whose every true effect moves the data by at least this
#: share of the noise floor (:mod:`dr_bench.diagnosis.visibility`), at three such shares
VISIBLE_AT = (0.03, WEAK, 0.3)


def visible(row: dict[str, Any], share: float) -> bool:
    """Every true effect of the case moves its one-step predictions by at least ``share`` of its floor
    (a case without one, or with a nil floor, is)."""
    return row["weakest_visibility"] == "" or row["weakest_visibility"] >= share


def goals(rows: list[dict[str, Any]]) -> dict[str, dict[str, list[int]]]:
    """[count, cases] of each of :data:`GOALS`, on all cases and on the visible ones at each share of
    :data:`VISIBLE_AT`."""
    subsets = {"all cases": rows, **{f"every effect >= {share:g} floor": [r for r in rows if visible(r, share)]
                                     for share in VISIBLE_AT}}
    return {name: {title: [sum(bool(r[what]) for r in subset if counts(r)), sum(1 for r in subset if counts(r))]
                   for title, counts, what in GOALS} for name, subset in subsets.items()}


def _effect_names(row: dict[str, Any]) -> set[str]:
    parts = [p for p in row["effects"].split("+") if p] + [p for p in row["exclude"].split("+") if p]
    return {p.split("=")[0] for p in parts}


def summarize(results: list[dict[str, Any]], seed: int, drawing: str = "strength") -> dict[str, Any]:
    rows = case_rows(results)
    by_effect = {}
    for name in EFFECTS:
        subset = [r for r in rows if name in _effect_names(r)]
        if subset:
            by_effect[name] = _group(subset)
    by_noise = {f"{level:g}": _group([r for r in rows if r["noise"] == level]) for level in NOISE_LEVELS
                if any(r["noise"] == level for r in rows)}
    by_condition = {
        "full state": _group([r for r in rows if not r["obs_only"] and not r["short"]]),
        "observation-only": _group([r for r in rows if r["obs_only"]]),
        "short file": _group([r for r in rows if r["short"]]),
        "near the limit": _group([r for r in rows if r["near_limit"]]),
        "weakest effect < 0.1 floor": _group([r for r in rows if r["weakest_visibility"] != ""
                                               and r["weakest_visibility"] < WEAK]),
        **{engine: _group([r for r in rows if r["backend"] == engine]) for engine in CASE_ENGINES},
    }
    by_kind = {kind: _group([r for r in rows if r["kind"] == kind]) for kind in dict.fromkeys(SCHEDULE)
               if any(r["kind"] == kind for r in rows)}
    return {"cases": len(rows), "seed": seed, "drawing": drawing, "commits": _commits(results),
            "power": power_summary(rows),
            "baseline": baseline_comparison(rows),
            "visibility_added": _commits(results, "visibility_provenance"), "goals": goals(rows),
            "overall": _group(rows),
            "by_kind": by_kind, "by_effect": by_effect, "by_noise": by_noise,
            "by_condition": {k: v for k, v in by_condition.items() if v["cases"]},
            "refused": {str(r["spec"]["index"]): r[REFUSED] for r in results if REFUSED in r}}


def _commits(results: list[dict[str, Any]], key: str = "provenance") -> dict[str, int]:
    """How many cases each commit diagnosed ("+" after one with local changes; "unknown" without a record);
    with ``key="visibility_provenance"``, how many were given their visibility afterwards, by commit."""
    counts: dict[str, int] = {}
    for result in results:
        if key not in result and key != "provenance":
            continue
        git = result.get(key, {}).get("git", {})
        name = f"{git['commit'][:7]}{'+' if git.get('dirty') else ''}" if git.get("commit") else "unknown"
        counts[name] = counts.get(name, 0) + 1
    return counts


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        return f"{value:.2f}"
    return str(value)


COLUMNS = ("cases", "in_library", "top1", "verdict_correct", "param_error_median", "param_error_under_10pct",
           "shrinkage_median", "missed_in_library", "withheld", "withheld_false_rate", "withheld_missed", "clean",
           "clean_false_rate", "seconds_mean")


def summary_markdown(summary: dict[str, Any], command: str) -> str:
    commits = ", ".join(f"{name} ({n})" for name, n in summary.get("commits", {}).items())
    added = ", ".join(f"{name} ({n})" for name, n in summary.get("visibility_added", {}).items())
    lines = [f"# Diagnosis suite: {summary['cases']} cases, seed {summary['seed']}", "", f"`{command}`", "",
             f"Cases diagnosed at commit: {commits}." + (f" Visibility added to older case files at: {added}."
                                                        if added else ""), "",
             "Rates are fractions of the cases in the row; in-library = single, pair and multi cases (the right "
             "answer is their effect set), withheld = the true effect (or, in multi_withheld, one of the "
             "effects) excluded (right answer: unexplained), "
             "clean = no effect (right answer: no_gap). top1: the best-ranked candidate is the true effect "
             "set; verdict_correct: status explained with the true effects; param error: |fitted - true| / "
             "true, median over in-library cases; shrinkage: held-out explained fraction of the true "
             "candidate, median; missed: verdict no_gap although there is an effect; withheld false rate: an effect was named "
             "(explained) although the true one was withheld.", ""]
    refused = summary.get("refused", {})
    if refused:
        lines += [f"Refused by the kit, in no row below: {len(refused)} case{'s' if len(refused) > 1 else ''} ("
                  + "; ".join(f"case {k}: {why}" for k, why in refused.items()) + ").", ""]
    lines += _goals_markdown(summary.get("goals", {}))
    header = "| group | " + " | ".join(COLUMNS) + " |"
    rule = "|" + "---|" * (len(COLUMNS) + 1)
    for title, groups in (("Overall", {"all": summary["overall"]}), ("By kind", summary.get("by_kind", {})),
                          ("By effect", summary["by_effect"]),
                          ("By sensor noise level (fraction of each signal's spread)", summary["by_noise"]),
                          ("By condition", summary["by_condition"])):
        lines += [f"## {title}", "", header, rule]
        for name, g in groups.items():
            lines.append(f"| {name} | " + " | ".join(_fmt(g[c]) for c in COLUMNS) + " |")
        lines.append("")
    return "\n".join(lines)


def _goals_markdown(counts: dict[str, dict[str, list[int]]]) -> list[str]:
    if not counts:
        return []
    subsets = list(counts)
    lines = ["## The goals, on all cases and on the cases whose every true effect is visible", "",
             "Counts (rate). A true effect's visibility: the mean squared standardized change it makes in the "
             "one-step predictions, as a share of the diagnosis' noise floor (suite_cases.csv, "
             "weakest_visibility); cases without a replayed effect, or with a nil floor, count as visible.", "",
             "| goal | " + " | ".join(subsets) + " |", "|" + "---|" * (len(subsets) + 1)]
    for title in counts[subsets[0]]:
        cells = [f"{k}/{n} ({k / n:.2f})" if n else "–" for k, n in (counts[name][title] for name in subsets)]
        lines.append(f"| {title} | " + " | ".join(cells) + " |")
    return lines + [""]


#: the suite's tables, written all or none in its folder (and in --results-dir)
SUITE_FILES = ("suite_cases.csv", "suite_summary.csv", "suite.md", "suite_summary.json", "suite_power.md",
               "suite_power.png")


def write_tables(results: list[dict[str, Any]], summary: dict[str, Any], out_dir: Path, command: str,
                 extra: dict[str, str] | None = None) -> None:
    """The suite's tables, and ``extra`` text files (name -> text), written all or none in ``out_dir``."""
    rows = case_rows(results)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]) if rows else ["case"])
    writer.writeheader()
    writer.writerows(rows)
    cases_csv = buffer.getvalue()
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["table", "group", *COLUMNS])
    for title, groups in (("overall", {"all": summary["overall"]}), ("kind", summary.get("by_kind", {})),
                          ("effect", summary["by_effect"]),
                          ("noise", summary["by_noise"]), ("condition", summary["by_condition"])):
        for name, g in groups.items():
            writer.writerow([title, name, *[g[c] for c in COLUMNS]])
    with written_together(out_dir, "suite") as stage:
        atomic_write_text(stage("suite_cases.csv"), cases_csv)
        atomic_write_text(stage("suite_summary.csv"), buffer.getvalue())
        atomic_write_text(stage("suite.md"), summary_markdown(summary, command) + "\n")
        atomic_write_json(stage("suite_summary.json"), {**summary, "command": command})
        atomic_write_text(stage("suite_power.md"), f"`{command}`\n\n" + power_markdown(summary["power"])
                          + "\n" + baseline_markdown(summary.get("baseline")) + "\n")
        power_figure(summary["power"], stage("suite_power.png"))
        for name, text in (extra or {}).items():
            atomic_write_text(stage(name), text)


#: the table of two suites side by side, written in the later one's folder
BESIDE_FILE = "suite_beside.md"


def finished_cases(folder: Path) -> list[dict[str, Any]]:
    """The finished case files of a suite folder, in case order (ValueError naming the folder when none)."""
    results = []
    for path in sorted((Path(folder) / "cases").glob("*.json")):
        try:
            results.append(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path} is not a readable case file ({exc})") from None
    if not results:
        raise ValueError(f"{folder} holds no finished suite cases (cases/*.json)")
    return sorted(results, key=lambda r: r["spec"]["index"])


def beside_table(summary: dict[str, Any], other: Path, command: str) -> str:
    """This suite's binned rates (``summary``, of :func:`summarize`) and those of the finished cases in folder
    ``other`` side by side, per lambda bin: a test seed's figures beside the development seed's, to see whether
    each lies within the other's interval."""
    theirs = finished_cases(other)
    try:  # the suite seed its tables were written for (a case's own seed is drawn from it)
        other_name = f"seed {json.loads((other / 'suite_summary.json').read_text())['seed']}"
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        other_name = str(other)
    summaries = {f"{other_name} ({len(theirs)} cases)": power_summary(case_rows(theirs)),
                 f"seed {summary['seed']} ({summary['cases']} cases)": summary["power"]}
    return f"`{command}`\n\n" + beside_markdown(summaries)
