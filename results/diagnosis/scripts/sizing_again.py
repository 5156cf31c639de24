"""Which case files of a suite would be sized differently by today's code: each case sized again on its data
(:func:`dr_bench.diagnosis.suite.strength.size_case`, replays only, no diagnosis) and its sized values
compared with the file's. A case listed is made and diagnosed again by deleting its file and resuming the suite.

    python results/diagnosis/scripts/sizing_again.py results/diagnosis/suite_dev_seed1
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from case_files import suite_seed
from dr_bench.diagnosis.suite.cases import case_data, make_case
from dr_bench.diagnosis.suite.strength import size_case


def main(folder: str) -> None:
    changed = []
    for path in sorted(Path(folder, "cases").glob("case_*.json")):
        case = json.loads(path.read_text())
        if "effects" not in case:
            continue
        spec = make_case(case["spec"]["index"], suite_seed(case))
        sized, _ = size_case(spec, case_data)
        same = set(sized.effects) == set(case["effects"]) and all(
            math.isclose(sized.effects[n], case["effects"][n], rel_tol=1e-9, abs_tol=1e-12) for n in sized.effects)
        if not same:
            changed.append(spec.index)
            print(f"{spec.name}: file {case['effects']}, today {sized.effects}", flush=True)
    print(f"{len(changed)} case(s) sized differently today: {' '.join(map(str, changed))}")


if __name__ == "__main__":
    main(sys.argv[1])
