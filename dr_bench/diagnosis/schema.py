"""The report's schema (JSON Schema, draft 2020-12) and a dependency-free validator for it."""

from __future__ import annotations

import math
from typing import Any

from dr_bench.domain.effects import EFFECTS
from dr_bench.envs.hopper import OBSERVATION_NAMES

_NUMBER = {"type": "number"}
_PARAMS = {
    "type": "object",
    "propertyNames": {"enum": list(EFFECTS)},
    "additionalProperties": {"type": "object", "additionalProperties": _NUMBER, "minProperties": 1,
                             "maxProperties": 1},
}
_EFFECT_LIST = {"type": "array", "items": {"enum": list(EFFECTS)}, "maxItems": 2}

REPORT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "dr-bench gap diagnosis report",
    "type": "object",
    "required": ["where", "horizon", "candidates", "verdict", "gap", "return_gap"],
    "properties": {
        "where": {
            "type": "array", "minItems": 1,
            "items": {"type": "object", "required": ["signal", "phase", "share"],
                      "properties": {"signal": {"enum": list(OBSERVATION_NAMES)},
                                     "phase": {"enum": ["stance", "flight"]},
                                     "share": {"type": "number", "minimum": 0, "maximum": 1}}},
        },
        "horizon": {
            "type": "array",
            "items": {"type": "object", "required": ["steps", "before", "after"],
                      "properties": {"steps": {"type": "integer", "minimum": 1}, "before": _NUMBER,
                                     "after": _NUMBER}},
        },
        "candidates": {
            "type": "array",
            "items": {"type": "object", "required": ["effects", "params", "explained"],
                      "properties": {"effects": {**_EFFECT_LIST, "minItems": 1}, "params": _PARAMS,
                                     "explained": _NUMBER}},
        },
        "verdict": {
            "type": "object", "required": ["status", "effects", "params", "explained"],
            "properties": {"status": {"enum": ["explained", "unexplained", "no_gap"]}, "effects": _EFFECT_LIST,
                           "params": _PARAMS, "explained": _NUMBER},
        },
        "gap": {
            "type": "object", "required": ["metric", "before", "after", "split"],
            "properties": {"metric": {"type": "string"}, "before": _NUMBER, "after": _NUMBER,
                           "split": {"const": "held-out"}},
        },
        "return_gap": {
            "oneOf": [{"type": "null"},
                      {"type": "object", "required": ["before", "after"],
                       "properties": {"before": _NUMBER, "after": _NUMBER}}],
        },
    },
}


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_params(params: Any, where: str, effects: list[str] | None = None) -> None:
    if not isinstance(params, dict):
        raise ValueError(f"{where}: params must be an object")
    for name, inner in params.items():
        if name not in EFFECTS:
            raise ValueError(f"{where}: unknown effect {name!r} in params")
        key = EFFECTS[name].key
        if not isinstance(inner, dict) or set(inner) != {key} or not _number(inner[key]):
            raise ValueError(f"{where}: params[{name!r}] must be {{{key!r}: number}}")
    if effects is not None and set(params) != set(effects):
        raise ValueError(f"{where}: params name {sorted(params)} but effects are {sorted(effects)}")


def _check_effects(effects: Any, where: str, allow_empty: bool) -> None:
    if not isinstance(effects, list) or len(effects) > 2 or (not allow_empty and not effects):
        raise ValueError(f"{where}: effects must be a list of {'0' if allow_empty else '1'} to 2 effect names")
    for name in effects:
        if name not in EFFECTS:
            raise ValueError(f"{where}: unknown effect {name!r}")


def validate_report(report: Any) -> None:
    """Check a report against :data:`REPORT_SCHEMA` (and that shares sum to 1); ValueError if not."""
    if not isinstance(report, dict):
        raise ValueError("report must be a JSON object")
    for key in REPORT_SCHEMA["required"]:
        if key not in report:
            raise ValueError(f"report lacks the key {key!r}")
    where = report["where"]
    if not isinstance(where, list) or not where:
        raise ValueError("where must be a non-empty list")
    total = 0.0
    for i, cell in enumerate(where):
        if not isinstance(cell, dict) or cell.get("signal") not in OBSERVATION_NAMES \
                or cell.get("phase") not in ("stance", "flight") or not _number(cell.get("share")) \
                or not 0 <= cell["share"] <= 1:
            raise ValueError(f"where[{i}] must be {{signal: observation name, phase: stance|flight, share: 0..1}}")
        total += cell["share"]
    if abs(total - 1.0) > 1e-6:
        raise ValueError(f"where shares sum to {total}, not 1")
    if any(where[i]["share"] < where[i + 1]["share"] for i in range(len(where) - 1)):
        raise ValueError("where must be sorted, largest share first")
    for i, row in enumerate(report["horizon"]):
        if not isinstance(row, dict) or not isinstance(row.get("steps"), int) or row["steps"] < 1 \
                or not _number(row.get("before")) or not _number(row.get("after")):
            raise ValueError(f"horizon[{i}] must be {{steps: int >= 1, before: number, after: number}}")
    if not isinstance(report["candidates"], list):
        raise ValueError("candidates must be a list")
    for i, cand in enumerate(report["candidates"]):
        if not isinstance(cand, dict) or not _number(cand.get("explained")):
            raise ValueError(f"candidates[{i}] must have a numeric 'explained'")
        _check_effects(cand.get("effects"), f"candidates[{i}]", allow_empty=False)
        _check_params(cand.get("params"), f"candidates[{i}]", cand["effects"])
    explained = [c["explained"] for c in report["candidates"]]
    if any(explained[i] < explained[i + 1] for i in range(len(explained) - 1)):
        raise ValueError("candidates must be sorted, best first")
    verdict = report["verdict"]
    if not isinstance(verdict, dict) or verdict.get("status") not in ("explained", "unexplained", "no_gap"):
        raise ValueError("verdict.status must be explained, unexplained or no_gap")
    _check_effects(verdict.get("effects"), "verdict", allow_empty=True)
    _check_params(verdict.get("params"), "verdict", verdict["effects"])
    if not _number(verdict.get("explained")):
        raise ValueError("verdict.explained must be a number")
    if verdict["status"] != "explained" and verdict["effects"]:
        raise ValueError(f"verdict {verdict['status']} must have an empty effects list")
    if verdict["status"] == "explained" and not verdict["effects"]:
        raise ValueError("an explained verdict names its effects")
    gap = report["gap"]
    if not isinstance(gap, dict) or not isinstance(gap.get("metric"), str) or gap.get("split") != "held-out" \
            or not _number(gap.get("before")) or not _number(gap.get("after")):
        raise ValueError("gap must be {metric: str, before: number, after: number, split: 'held-out'}")
    rg = report["return_gap"]
    if rg is not None and (not isinstance(rg, dict) or not _number(rg.get("before")) or not _number(rg.get("after"))):
        raise ValueError("return_gap must be null or {before: number, after: number}")
