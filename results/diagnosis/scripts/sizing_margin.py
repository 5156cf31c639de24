"""How many of a suite's cases the sizing's margin from the effect bounds changes: cases whose sized values
(their case files' ``effects``) lie outside :func:`dr_bench.diagnosis.suite.strength.sizing_range`, and how
the diagnosis scored on them. Reads the case files only; runs nothing.

    python results/diagnosis/scripts/sizing_margin.py results/diagnosis/suite_test_seed2
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from dr_bench.diagnosis.suite.strength import FIXED_SIZE, sizing_range


def outside(effects: dict[str, float]) -> dict[str, float]:
    """The effects of a case whose values lie outside their sizing range."""
    found = {}
    for name, value in effects.items():
        if name in FIXED_SIZE:
            continue
        low, high = sizing_range(name)
        if not low - 1e-9 <= value <= high + 1e-9:
            found[name] = value
    return found


def main(folder: str) -> None:
    cases = sorted(Path(folder, "cases").glob("case_*.json"))
    touched, right = [], 0
    for path in cases:
        case = json.loads(path.read_text())
        if "effects" not in case:  # refused: no sized values recorded
            continue
        values = outside(case["effects"])
        if values:
            correct = bool(case["score"]["correct"])
            right += correct
            lam = case["strength"].get("weakest_lambda")
            touched.append(f"{case['spec']['index']:>4} {case['spec']['kind']:<15} {case['spec']['backend']:<9} "
                           f"lambda {lam if lam is None else round(lam)!s:>6} {'right' if correct else 'WRONG'} "
                           + ", ".join(f"{n}={v:.3g}" for n, v in values.items()))
    print(f"{folder}: {len(touched)} of {len(cases)} cases have a sized value outside the sizing range; "
          f"{right} of them scored right")
    print("\n".join(touched))


if __name__ == "__main__":
    main(sys.argv[1])
