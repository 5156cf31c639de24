#!/usr/bin/env bash
# The diagnosis on the multi scenario's real system (dr_bench/domain/scenarios.py), with the data budget the
# benchmark's diagnosed configurations get (100 smooth-policy episodes), on both engines, at sensor noise 0 and
# 0.02, over 5 data seeds: does it name every effect of the gap, each value within 5 %, and how often does each
# 95 % interval cover the truth (the widening diagnosed-dr needs)? Run from the repository root; writes the
# reports here and table.md.
set -euo pipefail
HERE=results/multi_scenario_diagnosis
DATA=$(mktemp -d)
MULTI=$(python -c "import json; from dr_bench.domain.scenarios import SCENARIOS; print(json.dumps(SCENARIOS['multi'].target))")
echo "$MULTI" > "$DATA/multi.json"
for ENGINE in mujoco pybullet; do
  for NOISE in 0 0.02; do
    for SEED in 0 1 2 3 4; do
      NAME="${ENGINE}_noise${NOISE}_seed${SEED}"
      [ -f "$HERE/${NAME}_report.json" ] && continue  # resumes: a finished case is kept
      dr-bench collect --backend "$ENGINE" --domain "$DATA/multi.json" --policy smooth --episodes 100 --seed "$SEED" \
        --sensor-noise "$NOISE" --out "$DATA/$NAME.npz"
      dr-bench diagnose "$DATA/$NAME.npz" --backend "$ENGINE" --domain source --seed "$SEED" --quiet \
        --out "$DATA/$NAME.json" --write-domain "$HERE/${NAME}_fix.json" > /dev/null
      cp "$DATA/$NAME.json" "$HERE/${NAME}_report.json"
    done
  done
done
rm -r "$DATA"
python - "$HERE" <<'PY'
import json, sys
from pathlib import Path
from dr_bench.domain.parameters import resolve_domain
from dr_bench.domain.scenarios import SCENARIOS
here = Path(sys.argv[1])
truth, source = resolve_domain(SCENARIOS["multi"].target), resolve_domain("source")
gap = [n for n in truth.as_dict() if truth.as_dict()[n] != source.as_dict()[n]]
lines = [f"The gap: {', '.join(f'{n} {source.as_dict()[n]:g} -> {truth.as_dict()[n]:g}' for n in gap)}.", "",
         "| engine | sensor noise | seed | verdict | named | every effect named | worst error | intervals covering the truth | needed widening |",
         "|---|---|---|---|---|---|---|---|---|"]
for path in sorted(here.glob("*_fix.json")):
    fix = json.loads(path.read_text())
    engine, noise, seed = path.stem.removesuffix("_fix").split("_")
    named = sorted(n for n in fix["domain"] if fix["domain"][n] != source.as_dict()[n])
    errors = {n: abs(fix["domain"][n] / truth.as_dict()[n] - 1) for n in gap}
    covered, widen = [], []
    for n, (low, high) in fix["intervals"].items():
        value, true = fix["domain"][n], truth.as_dict()[n]
        covered.append(low <= true <= high)
        side = (value - low) if true < value else (high - value)
        widen.append(abs(true - value) / side if side > 0 else float("inf"))
    lines.append(f"| {engine} | {noise.removeprefix('noise')} | {seed.removeprefix('seed')} | {fix['verdict']} | "
                 f"{', '.join(named) or 'none'} | {set(gap) <= set(named)} | {100 * max(errors.values()):.1f} % | "
                 f"{sum(covered)}/{len(covered)} | {max(widen, default=0):.2f} |")
(here / "table.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
