#!/usr/bin/env bash
# Is the multi scenario's PyBullet damping at 2 % sensor noise off by more than 5 % for want of data? The same
# collect and diagnose as ../run.sh, with EPISODES (default 400, four times the benchmark's budget) smooth-policy
# episodes instead of 100; the data seeds of ../run.sh, so that more data is the only change. Writes
# more_episodes/<engine>_noise<noise>_seed<seed>_{report,fix}.json and more_episodes/table.md (each value's error
# and its 95 % interval's half-width, in per cent of the truth, beside the 100-episode case). Resumes: a finished
# case is kept.
#   bash results/multi_scenario_diagnosis/scripts/more_episodes.sh [EPISODES] [ENGINE] [NOISE] [SEEDS]
set -euo pipefail
EPISODES=${1:-400}
ENGINE=${2:-pybullet}
NOISE=${3:-0.02}
SEEDS=${4:-"1 2 0 3 4"}
HERE=results/multi_scenario_diagnosis
OUT=$HERE/more_episodes
mkdir -p "$OUT"
DATA=$(mktemp -d)
trap 'rm -rf "$DATA"' EXIT
python -c "import json; from dr_bench.domain.scenarios import SCENARIOS; print(json.dumps(SCENARIOS['multi'].target))" \
  > "$DATA/multi.json"
for SEED in $SEEDS; do
  NAME="${ENGINE}_noise${NOISE}_seed${SEED}"
  [ -f "$OUT/${NAME}_report.json" ] && continue
  dr-bench collect --backend "$ENGINE" --domain "$DATA/multi.json" --policy smooth --episodes "$EPISODES" \
    --seed "$SEED" --sensor-noise "$NOISE" --out "$DATA/$NAME.npz"
  dr-bench diagnose "$DATA/$NAME.npz" --backend "$ENGINE" --domain source --seed "$SEED" --quiet \
    --out "$DATA/$NAME.json" --write-domain "$DATA/${NAME}_fix.json" > /dev/null
  cp "$DATA/${NAME}_fix.json" "$OUT/${NAME}_fix.json"
  cp "$DATA/$NAME.json" "$OUT/${NAME}_report.json"  # last: a report marks the case finished
done
python - "$HERE" "$EPISODES" <<'PY'
import json, sys
from pathlib import Path
from dr_bench.domain.parameters import resolve_domain
from dr_bench.domain.scenarios import SCENARIOS
here, episodes = Path(sys.argv[1]), sys.argv[2]
truth, source = resolve_domain(SCENARIOS["multi"].target).as_dict(), resolve_domain("source").as_dict()
gap = [n for n in truth if truth[n] != source[n] and n != "action_delay"]


def cells(path: Path) -> str:
    fix = json.loads(path.read_text())
    out = []
    for n in gap:
        value, (low, high) = fix["domain"][n], fix["intervals"].get(n, (float("nan"),) * 2)
        out.append(f"{100 * (value / truth[n] - 1):+.1f} % ± {100 * (high - low) / 2 / truth[n]:.1f} %")
    return f"{fix['verdict']} | " + " | ".join(out)


lines = [f"Each value's error and its 95 % interval's half-width, in per cent of the truth "
         f"({', '.join(f'{n} {truth[n]:g}' for n in gap)}).", "",
         f"| case | episodes | verdict | {' | '.join(gap)} |", "|---|---|---|" + "---|" * len(gap)]
for path in sorted((here / "more_episodes").glob("*_fix.json")):
    name = path.name.removesuffix("_fix.json")
    lines.append(f"| {name} | 100 | {cells(here / f'{name}_fix.json')} |")
    lines.append(f"| {name} | {episodes} | {cells(path)} |")
(here / "more_episodes" / "table.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
