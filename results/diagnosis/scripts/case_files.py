"""What the scripts here share: a suite's case files, each case's spec as it was sized, its data made again
(deterministic from the file) and the report's named set."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from dr_bench.diagnosis.suite.cases import CaseSpec, case_data, make_case


def suite_seed(case: dict[str, Any]) -> int:
    """The suite seed a case file was made with, read from its recorded command (``--seed N``)."""
    command = case["provenance"]["command"]
    return int(command[command.index("--seed") + 1])


def diagnosed_cases(folder: str, cases: str = "") -> Iterator[dict[str, Any]]:
    """The case files of a suite folder that hold a report, in case order; ``cases``: FIRST-LAST (all where empty)."""
    first, last = (int(x) for x in cases.split("-")) if cases else (0, 10**9)
    for path in sorted(Path(folder, "cases").glob("case_*.json")):
        case = json.loads(path.read_text())
        if first <= case["spec"]["index"] <= last and "report" in case:
            yield case


def sized_case(case: dict[str, Any]) -> CaseSpec:
    """A case file's spec with the effects it was diagnosed with (as sized)."""
    return replace(make_case(case["spec"]["index"], suite_seed(case)), effects=case["effects"])


def named_values(case: dict[str, Any]) -> dict[str, float]:
    """The report's named set as fitted; its best candidate where nothing is named (none without one)."""
    report = case["report"]
    if report["verdict"]["status"] == "explained":
        return report["verdict"]["params"]
    return report["candidates"][0]["params"] if report["candidates"] else {}


__all__ = ["case_data", "diagnosed_cases", "named_values", "sized_case", "suite_seed"]
