#!/usr/bin/env bash
# Which of DROID's points identifies the masses best: the last iterate (the seed report's), the mean of the last
# five, or the lowest distance among both and every iterate ("best", the kit's default), at each learning rate
# eta of the tuning grid, on the benchmark's own calibration data (100 smooth-policy episodes of each engine's
# target domain, seed 0). Run from the repository root; writes one JSON per calibration and table.md here.
set -euo pipefail
HERE=results/droid_result_choice
DATA=$(mktemp -d)
for ENGINE in mujoco pybullet; do
  dr-bench collect --backend "$ENGINE" --domain target --policy smooth --episodes 100 --seed 0 --out "$DATA/$ENGINE.npz"
  for ETA in 0.125 0.25 0.5 1.0; do
    for RESULT in last average best; do
      dr-bench calibrate --real "$DATA/$ENGINE.npz" --backend "$ENGINE" --method droid --lr "$ETA" --result "$RESULT" \
        --quiet --out "$HERE/${ENGINE}_eta${ETA}_${RESULT}.json"
    done
  done
done
rm -r "$DATA"
python - "$HERE" <<'PY'
import json, sys
from pathlib import Path
here = Path(sys.argv[1])
truth = 3.53429174
lines = ["| engine | eta | result | torso (kg) | torso error | distance |", "|---|---|---|---|---|---|"]
for path in sorted(here.glob("*_eta*_*.json"), key=lambda p: (p.name.split("_")[0], float(p.name.split("_eta")[1].split("_")[0]), p.stem.split("_")[-1])):
    engine, rest = path.stem.split("_eta")
    eta, result = rest.split("_")
    record = json.loads(path.read_text())
    torso = record["identified"]["torso_mass"]
    lines.append(f"| {engine} | {eta} | {result} | {torso:.4f} | {100 * (torso / truth - 1):+.2f} % | {record['distance']:.4f} |")
(here / "table.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
