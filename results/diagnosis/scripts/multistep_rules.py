"""Would another multi-step rule refuse the named set of an explained case? Read from the reports only (each
horizon's excess, floor and SE, for the simulator and the named set), nothing is run again.

The kit's rule (dr_bench/diagnosis/multistep.py, ``passes``, called here on the report's points) lets a candidate
through where, at every horizon, excess <= z SE + tolerance x floor, and where it leaves at most ``leave`` of the
simulator's excess at one horizon where that excess is significant. Two stricter readings, for a later release to
measure:
- ``max``: the tolerance and the sampling error as alternatives, not a sum: excess <= max(z SE, tolerance x floor);
- ``every``: at most ``leave`` of the simulator's excess left at every horizon where it is significant.
Each case is scored as the suite scored it (its case file's ``score``, so a suite still running can be read):
right, a false verdict (a withheld effect explained away), or another miss (a wrong set). A right answer refused
is a cost; a false verdict refused is a gain (the search might then name another set: this reading cannot say
which).

Usage: python results/diagnosis/scripts/multistep_rules.py SUITE_DIR [SUITE_DIR ...]
"""
from __future__ import annotations

import argparse
import collections

from case_files import diagnosed_cases

from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.multistep import MultiStep, passes


def multistep(point: dict) -> MultiStep:
    """A report's multi-step point as the kit's own record."""
    return MultiStep(steps=point["steps"], error=point["error"], floor=point["floor"], se=point["se"],
                     starts=point["starts"], se_blocks=point.get("se_blocks") or 0.0)


def kit_rule(points: list[dict], nominal: list[dict], cfg: DiagnosisConfig) -> bool:
    """The kit's multi-step test of a candidate (``horizon_passes`` for a fitted set)."""
    return passes([multistep(p) for p in points], cfg.z, cfg.multistep_floor_tolerance,
                  [multistep(r) for r in nominal], cfg.multistep_fit_share, cfg.multistep_leave)


def variant_rule(points: list[dict], nominal: list[dict], cfg: DiagnosisConfig, combine: str, every: bool) -> bool:
    """The kit's test read another way: ``combine`` "sum" (the kit's) or "max" (the two allowances as
    alternatives); ``every``: the left share at every significant horizon, not at one."""
    z, tolerance = cfg.z, cfg.multistep_floor_tolerance
    for p, r in zip(points, nominal):
        allowed = cfg.multistep_fit_share * max(r["excess"], 0.0)
        sampling, floor = z * p["se"], tolerance * p["floor"]
        bound = sampling + floor if combine == "sum" else max(sampling, floor)
        if p["excess"] > bound + allowed:
            return False
    seen = [i for i, r in enumerate(nominal) if r["excess"] > z * r["se"]]
    if not seen:
        seen = [max(range(len(nominal)), key=lambda i: nominal[i]["excess"] / max(nominal[i]["se"], 1e-300))]
    left = [points[i]["excess"] <= cfg.multistep_leave * max(nominal[i]["excess"], 0.0)
            + cfg.multistep_fit_share * max(nominal[i]["excess"], 0.0) for i in seen]
    return all(left) if every else any(left)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("suites", nargs="+")
    args = parser.parse_args()
    cfg = DiagnosisConfig()
    variants = {"max": ("max", False), "every": ("sum", True), "max+every": ("max", True)}
    rules = ("kit", *variants)
    for folder in args.suites:
        counts: dict[str, collections.Counter] = {name: collections.Counter() for name in rules}
        refused: dict[str, list[str]] = collections.defaultdict(list)
        totals: collections.Counter = collections.Counter()
        for case in diagnosed_cases(folder):
            report = case["report"]
            if report["verdict"]["status"] != "explained":
                continue
            named = report["verdict"]["effects"]
            tests = {tuple(m["effects"]): m["points"] for m in report["multistep"]}
            if tuple(named) not in tests or () not in tests:
                continue
            score = case["score"]
            outcome = "right" if score["correct"] else "false verdict" if score.get("false_verdict") else "another miss"
            totals[outcome] += 1
            points, nominal = tests[tuple(named)], tests[()]
            for name in rules:
                passed = (kit_rule(points, nominal, cfg) if name == "kit"
                          else variant_rule(points, nominal, cfg, *variants[name]))
                if not passed:
                    counts[name][outcome] += 1
                    refused[name].append(str(case["spec"]["index"]))
        print(f"{folder}: explained cases with a multi-step test of the named set: "
              + ", ".join(f"{n} {k}" for k, n in sorted(totals.items())))
        for name in rules:
            print(f"  {name}: refuses " + ", ".join(f"{counts[name][k]} {k}" for k in sorted(totals))
                  + (f" (cases {', '.join(refused[name])})" if refused[name] else ""))


if __name__ == "__main__":
    main()
