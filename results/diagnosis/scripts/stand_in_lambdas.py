"""For a suite's withheld cases that the diagnosis explained (a false verdict): lambda of the named set,
as fitted, against the truth (:func:`dr_bench.diagnosis.power.reading_lambda`), beside the withheld
effect's own lambda. Below 10, no test at the report's level tells the stand-in from the truth on that
case's held-out rows. Makes each case's data again (deterministic from its file) and replays them twice.

    python results/diagnosis/scripts/stand_in_lambdas.py results/diagnosis/suite_test_seed2 [--min-lambda 10]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from case_files import sized_case
from dr_bench.diagnosis.power import reading_lambda
from dr_bench.diagnosis.suite.cases import WITHHELD, case_data
from dr_bench.domain.parameters import TARGET
from dr_bench.rollout.replay import make_simulator


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folder")
    parser.add_argument("--min-lambda", type=float, default=10.0, help="the withheld effects' own lambda, at least")
    args = parser.parse_args()
    print("case | kind | engine | noise | withheld | own lambda | named | lambda of the named set against the truth")
    print("---|---|---|---|---|---|---|---")
    for path in sorted(Path(args.folder, "cases").glob("case_*.json")):
        case = json.loads(path.read_text())
        spec = case["spec"]
        if spec["kind"] not in WITHHELD or "report" not in case or case["report"]["verdict"]["status"] != "explained":
            continue
        own = min(case["strength"]["lambda"].get(n, float("inf")) for n in spec["exclude"])
        if own < args.min_lambda:
            continue
        sized = sized_case(case)
        real = case_data(sized)
        sim = make_simulator(sized.backend, sized.backend_options)
        try:
            lam = reading_lambda(real, sim, TARGET, sized.effects, case["report"]["verdict"]["params"], seed=sized.seed)
        finally:
            sim.close()
        verdict = "+".join(case["report"]["verdict"]["effects"])
        print(f"{spec['index']} | {spec['kind']} | {spec['backend']} | {spec['noise']:g} | {','.join(spec['exclude'])} | "
              f"{own:.0f} | {verdict} | {lam:.1f}", flush=True)


if __name__ == "__main__":
    main()
