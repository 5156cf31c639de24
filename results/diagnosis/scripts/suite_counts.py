"""The counts a suite folder's README quotes, from its ``suite_cases.csv``: verdicts right per weakest-lambda
bin (Wilson 95 % intervals; the bins of the kit's ``suite_power.md`` summed from 30 up), the effect set named on
in-library cases, false verdicts on clean and on withheld cases (also per sensor-noise level, and the share of the
gap each withheld false verdict's set removes), each engine's rate (and on observation-only files apart), the
joint-fit baseline beside the kit (once every case has it), the misses (and what they answered) and the median
time per case.

Usage: python results/diagnosis/scripts/suite_counts.py SUITE_DIR [--first N]
"""
from __future__ import annotations

import argparse
import collections
import csv
import statistics
from pathlib import Path

from dr_bench.diagnosis.suite.power_tables import wilson

IN_LIBRARY = ("single", "pair", "multi")
WITHHELD = ("withheld", "multi_withheld")


def rate(rows: list[dict[str, str]], key: str = "correct") -> str:
    k, n = sum(r[key] == "True" for r in rows), len(rows)
    low, high = wilson(k, n)
    return f"{k}/{n}" + (f", {k / n:.2f} [{low:.2f}, {high:.2f}]" if n else "")


def lam(row: dict[str, str]) -> float | None:
    return float(row["weakest_lambda"]) if row["weakest_lambda"] else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("suite", type=Path)
    parser.add_argument("--first", type=int, help="only cases numbered below this")
    args = parser.parse_args()
    with (args.suite / "suite_cases.csv").open() as handle:
        rows = [r for r in csv.DictReader(handle) if args.first is None or int(r["case"]) < args.first]
    # as the kit's own tables (suite_power.md): a withheld effect too weak for any test (below_limit) is
    # reported apart, in no lambda bin
    with_lambda = [r for r in rows if lam(r) is not None and r["below_limit"] != "True"]
    strong = [r for r in with_lambda if lam(r) >= 30]
    print(f"{len(rows)} cases: " + ", ".join(f"{sum(r['kind'] == k for r in rows)} {k}"
                                            for k in (*IN_LIBRARY, *WITHHELD, "clean")))
    print(f"weakest lambda >= 30: {rate(strong)}")
    print(f"10-30: {rate([r for r in with_lambda if 10 <= lam(r) < 30])}")
    print(f"3-10: {rate([r for r in with_lambda if 3 <= lam(r) < 10])}")
    print(f"set named, in-library, lambda >= 30: {rate([r for r in strong if r['kind'] in IN_LIBRARY])}")
    for engine in ("mujoco", "pybullet"):
        print(f"{engine} at lambda >= 30: {rate([r for r in strong if r['backend'] == engine])}")
        for obs_only, files in (("True", "observation-only files"), ("False", "files with states")):
            print(f"  {files}: {rate([r for r in strong if r['backend'] == engine and r['obs_only'] == obs_only])}")
    clean = [r for r in rows if r["kind"] == "clean"]
    print(f"clean: {rate(clean, 'false_verdict')} false verdicts")
    seen = [r for r in with_lambda if r["kind"] in WITHHELD and lam(r) >= 10]
    false = [r["case"] for r in seen if r["false_verdict"] == "True"]
    print(f"withheld, weakest lambda >= 10: {rate(seen, 'false_verdict')} false verdicts (cases {', '.join(false)})")
    # a share near 1: the stand-in leaves almost none of the gap the kit measures, so no share threshold refuses it
    print("  share of the held-out gap their named set removes: " + ", ".join(
        f"{r['case']} {float(r['top_explained']):.2f}" for r in seen if r["false_verdict"] == "True"))
    for noise in sorted({r["noise"] for r in rows}, key=float):
        at = [r for r in clean + seen if r["noise"] == noise]
        print(f"false verdicts at noise {noise} (clean, and withheld with lambda >= 10): {rate(at, 'false_verdict')}")
    misses = [r for r in strong if r["correct"] != "True"]
    answered = collections.Counter(
        f"{r['kind']}: {'a false explained' if r['false_verdict'] == 'True' else r['status'] if r['status'] != 'explained' else 'explained, a wrong set'}"
        for r in misses)
    print("misses at lambda >= 30 by what they answered: " + "; ".join(f"{k} {n}" for k, n in sorted(answered.items())))
    print("misses at lambda >= 30: " + "; ".join(
        f"{r['case']} {r['kind']} {r['backend']} noise {r['noise']} {r['effects']} -> {r['status']} {r['verdict']}"
        for r in strong if r["correct"] != "True"))
    if any(r["baseline_correct"] == "" for r in rows):
        print(f"baseline: {sum(r['baseline_correct'] != '' for r in rows)} of {len(rows)} cases scored so far")
    else:
        print(f"cases with a lambda: baseline {sum(r['baseline_correct'] == 'True' for r in with_lambda)} right, "
          f"the kit {sum(r['correct'] == 'True' for r in with_lambda)}, of {len(with_lambda)}; clean false verdicts: "
          f"baseline {sum(r['baseline_false_verdict'] == 'True' for r in clean)}, "
          f"the kit {sum(r['false_verdict'] == 'True' for r in clean)}, of {len(clean)}")
    print(f"median seconds per case: {statistics.median(float(r['seconds']) for r in rows):.0f}")


if __name__ == "__main__":
    main()
