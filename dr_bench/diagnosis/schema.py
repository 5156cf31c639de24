"""Checking a report (a dict, e.g. read back from a file) against :data:`REPORT_SCHEMA`, dependency-free.

The schema is generated from the report's dataclasses (:mod:`.report`); :func:`validate_report` walks
it (the subset of JSON Schema the generator writes), then checks what a schema cannot say: the shares
sum to 1, lists are sorted best first, params name the effects, a verdict's effects fit its status.
"""

from __future__ import annotations

import math
from typing import Any

from dr_bench.diagnosis.report import REPORT_SCHEMA, STATUSES

_TYPES = {"number": "a number", "integer": "an integer", "string": "a string", "boolean": "true or false",
          "array": "a list", "object": "an object", "null": "null"}


def _is(value: Any, kind: str) -> bool:
    if kind == "null":
        return value is None
    if kind == "boolean":
        return isinstance(value, bool)
    if kind in ("number", "integer"):
        return isinstance(value, (int, float) if kind == "number" else int) and not isinstance(value, bool)
    return isinstance(value, {"string": str, "array": list, "object": dict}[kind])


def check_schema(value: Any, schema: dict[str, Any], where: str) -> None:
    """ValueError naming the first place where ``value`` does not follow ``schema``."""
    if "oneOf" in schema or "anyOf" in schema:
        options = schema.get("oneOf") or schema["anyOf"]
        for option in options:
            try:
                check_schema(value, option, where)
                return
            except ValueError as exc:
                error = exc
        raise error
    kind = schema.get("type")
    if kind is not None and not _is(value, kind):
        raise ValueError(f"{where} must be {_TYPES[kind]}")
    if "enum" in schema and value not in schema["enum"]:
        raise ValueError(f"{where} must be one of {', '.join(map(str, schema['enum']))}, got {value!r}")
    if "const" in schema and value != schema["const"]:
        raise ValueError(f"{where} must be {schema['const']!r}")
    if ("minimum" in schema and value < schema["minimum"]) or ("maximum" in schema and value > schema["maximum"]):
        raise ValueError(f"{where} must lie in [{schema.get('minimum', '-inf')}, {schema.get('maximum', 'inf')}]")
    if kind == "array":
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", math.inf):
            raise ValueError(f"{where} must have {schema.get('minItems', 0)} to {schema.get('maxItems', 'any')} items")
        for i, item in enumerate(value):
            check_schema(item, schema.get("items", {}), f"{where}[{i}]")
    if kind == "object":
        _check_object(value, schema, where)


def _check_object(value: dict[str, Any], schema: dict[str, Any], where: str) -> None:
    for key in schema.get("required", []):
        if key not in value:
            raise ValueError(f"{where or 'report'} lacks the key {key!r}")
    if not schema.get("minProperties", 0) <= len(value) <= schema.get("maxProperties", math.inf):
        raise ValueError(f"{where} must have {schema.get('minProperties', 0)} to "
                         f"{schema.get('maxProperties', 'any')} keys")
    names = schema.get("propertyNames", {}).get("enum")
    properties = schema.get("properties", {})
    for key, item in value.items():
        if names is not None and key not in names:
            raise ValueError(f"{where}: unknown key {key!r}")
        inner = f"{where}.{key}" if where else key
        if key in properties:
            check_schema(item, properties[key], inner)
        elif "additionalProperties" in schema:
            check_schema(item, schema["additionalProperties"], inner)


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_params(params: dict[str, Any], where: str, effects: list[str]) -> None:
    for name, value in params.items():
        if not _finite(value):
            raise ValueError(f"{where}: params[{name!r}] must be a finite number")
    if set(params) != set(effects):
        raise ValueError(f"{where}: params name {sorted(params)} but effects are {sorted(effects)}")


def _check_sorted(values: list[float], what: str) -> None:
    if any(values[i] < values[i + 1] for i in range(len(values) - 1)):
        raise ValueError(f"{what} must be sorted, {'largest share' if what == 'where' else 'best'} first")


def validate_report(report: Any) -> None:
    """Check a report against :data:`REPORT_SCHEMA`, and that shares sum to 1, lists are sorted, params
    name the effects and the verdict's effects fit its status; ValueError if not."""
    if not isinstance(report, dict):
        raise ValueError("report must be a JSON object")
    check_schema(report, REPORT_SCHEMA, "")
    shares = [cell["share"] for cell in report["where"]]
    if not all(_finite(s) for s in shares) or abs(sum(shares) - 1.0) > 1e-6:
        raise ValueError(f"where shares sum to {sum(shares)}, not 1")
    _check_sorted(shares, "where")
    for i, row in enumerate(report["horizon"]):
        if not (_finite(row["before"]) and _finite(row["after"])):
            raise ValueError(f"horizon[{i}] must have finite before and after errors")
    for i, cand in enumerate(report["candidates"]):
        if not _finite(cand["explained"]):
            raise ValueError(f"candidates[{i}] must have a numeric 'explained'")
        _check_params(cand["params"], f"candidates[{i}]", cand["effects"])
    verdict = report["verdict"]
    ranked = report["candidates"]
    if verdict["status"] == STATUSES[0] and ranked and sorted(ranked[0]["effects"]) == sorted(verdict["effects"]):
        ranked = ranked[1:]  # the cause leads; a set grown on the multi-step error may explain a hair less
    _check_sorted([c["explained"] for c in ranked], "candidates")
    _check_params(verdict["params"], "verdict", verdict["effects"])
    if not _finite(verdict["explained"]):
        raise ValueError("verdict.explained must be a number")
    if verdict["status"] != STATUSES[0] and verdict["effects"]:
        raise ValueError(f"verdict {verdict['status']} must have an empty effects list")
    if verdict["status"] == STATUSES[0] and not verdict["effects"]:
        raise ValueError("an explained verdict names its effects")
    gap, rg = report["gap"], report["return_gap"]
    if not (_finite(gap["before"]) and _finite(gap["after"])):
        raise ValueError("gap must have finite before and after")
    if rg is not None and not (_finite(rg["before"]) and _finite(rg["after"])):
        raise ValueError("return_gap must be null or {before: number, after: number}")


__all__ = ["REPORT_SCHEMA", "check_schema", "validate_report"]
