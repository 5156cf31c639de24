"""The simulator fix a diagnosis names: its simulator's domain with the named effects set to their fitted
values, as a domain file that ``train --train-domain``, ``evaluate --domain``, ``collect --domain`` and
``benchmark`` read (:func:`dr_bench.domain.parameters.load_domain_file` takes its ``domain``).

Where the verdict is ``explained`` the fix is the named set; where it is ``unexplained`` the fix is the best
stand-in, and the file says so (``stand_in: true``): it shrinks the gap on these data but failed the tests
that would make it the cause. A ``no_gap`` verdict (or an unexplained one without a stand-in) gives the
simulator unchanged. Each fitted value's 95 % interval from the report rides along, keyed by the domain
parameter it sets (the action delay, an integer, has none).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dr_bench.domain.parameters import resolve_domain
from dr_bench.io import atomic_write_json
from dr_bench.provenance import PROVENANCE_KEY, provenance

FIX_KIND = "dr-bench simulator fix"


def simulator_fix(report: Mapping[str, Any]) -> dict[str, Any]:
    """The fix of a diagnosis report (a dict as :func:`dr_bench.diagnosis.diagnose` returns): its ``domain``
    (every parameter, the simulator's with the fitted ones set), their ``intervals``, and what it rests on."""
    verdict = report["verdict"]
    if verdict["status"] == "explained":
        part, basis = verdict, "explained"
    elif report.get("stand_in"):
        part, basis = report["stand_in"], "stand_in"
    else:
        part, basis = {"effects": [], "params": {}}, verdict["status"]
    domain = dict(report["simulator"]["domain"])
    intervals: dict[str, list[float]] = {}
    for name in part["effects"]:
        domain[name] = part["params"][name]
        low_high = (part.get("intervals") or {}).get(name)
        if low_high is not None:
            intervals[name] = [float(low_high[0]), float(low_high[1])]
    resolve_domain(domain)  # a report whose values leave the parameters' bounds is refused here
    return {"kind": FIX_KIND, "domain": domain, "intervals": intervals, "effects": list(part["effects"]),
            "basis": basis, "stand_in": basis == "stand_in", "verdict": verdict["status"],
            "explained": part.get("explained"), "simulator": dict(report["simulator"])}


def write_simulator_fix(report: Mapping[str, Any], path: str | Path) -> dict[str, Any]:
    """Write :func:`simulator_fix` of ``report`` to ``path`` (atomically, with provenance); returns it."""
    fix = simulator_fix(report)
    atomic_write_json(Path(path), {**fix, PROVENANCE_KEY: provenance()})
    return fix


def fix_line(fix: Mapping[str, Any], path: str | Path) -> str:
    """One line saying what the fix file holds, and plainly when it is a stand-in or no change at all."""
    changed = ", ".join(f"{n} = {fix['domain'][n]:.4g}"
                        for n in fix["effects"])
    if fix["basis"] == "explained":
        return f"simulator fix: {changed}; wrote {path}"
    if fix["stand_in"]:
        return (f"simulator fix is a STAND-IN, not the cause (the verdict is unexplained): {changed}; wrote {path}")
    return f"simulator fix: none (the verdict is {fix['verdict']}); the simulator as it is; wrote {path}"


__all__ = ["FIX_KIND", "fix_line", "simulator_fix", "write_simulator_fix"]
