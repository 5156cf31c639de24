#!/usr/bin/env bash
# A pilot of the multi scenario's 40 % condition before its grid (results/benchmark_multi_1m): does a policy
# trained in MuJoCo's source domain lose at least 40 % of what one trained on the multi target reaches there?
# On tuning seeds only (100-102), which no benchmark reports. Needs the runs of results/tune_1m_lin's
# learning-rate tune on disk (their model.zip is not committed). Run from the repository root; re-running resumes.
#   lower: the tune's source-trained policies at the preset's own rate (5e-4), evaluated on the multi target
#          (and on the seed target and the source, for scale), 50 episodes each;
#   upper: PPO many-env-lin trained on the multi target, 1M steps, seed 100, scored as the grid scores.
set -euo pipefail
HERE=results/multi_scenario_pilot
MULTI=$(mktemp --suffix=.json)
python -c "import json; from dr_bench.domain.scenarios import SCENARIOS; print(json.dumps(SCENARIOS['multi'].target))" > "$MULTI"
for SEED in 100 101 102; do
  RUN=results/tune_1m_lin/ppo_lr_mujoco/runs/ppo/learning_rate=0.0005_d9d5c433_s$SEED
  for DOMAIN in source target multi; do
    OUT="$HERE/lower_s${SEED}_$DOMAIN.json"
    [ -f "$OUT" ] && continue
    if [ "$DOMAIN" = multi ]; then D="$MULTI"; else D="$DOMAIN"; fi
    dr-bench evaluate "$RUN/model.zip" --backend mujoco --domain "$D" --episodes 50 --seed 7 --out "$OUT"
  done
done
rm "$MULTI"
dr-bench benchmark --scenario multi --configs upper --backends mujoco --seeds 100 --algos ppo --timesteps 1000000 \
  --eval-every-timesteps 25000 --eval-episodes 10 --final-episodes 50 --n-envs 32 --preset many-env-lin --workers 1 \
  --quiet --out "$HERE/upper"
