#!/usr/bin/env bash
# rl-zoo3's train command of docs/presets.md, -n 5000, without and with OMP_NUM_THREADS=1, interleaved, two
# rounds. Run from the repository root with the kit's venv active; writes into DIR (default a temporary folder).
# steps/s = the last total_timesteps / time_elapsed that SB3's logger prints; CPU seconds from /usr/bin/time.
set -u
conf="$PWD/dr_bench/agents/hyperparams/ppo.yml"
dir="${1:-$(mktemp -d)}"
mkdir -p "$dir" && cd "$dir" || exit 1
for i in 1 2; do
  for mode in default omp1; do
    if [ "$mode" = omp1 ]; then export OMP_NUM_THREADS=1; else unset OMP_NUM_THREADS; fi
    /usr/bin/time -f "cpu_user=%U cpu_sys=%S wall=%e" python -m rl_zoo3.train --algo ppo --env dr_bench/Hopper-v0 \
      --gym-packages dr_bench --conf-file "$conf" -n 5000 -f "logs_$mode$i" > "out_$mode$i.txt" 2> "err_$mode$i.txt"
    steps=$(grep total_timesteps "out_$mode$i.txt" | tail -1 | tr -dc '0-9')
    seconds=$(grep time_elapsed "out_$mode$i.txt" | tail -1 | tr -dc '0-9')
    echo "$mode round $i: $steps steps in $seconds s, $(tail -1 "err_$mode$i.txt")"
  done
done
