#!/usr/bin/env bash
# The tunings that choose results/benchmark_1m_lin's settings, on seeds no benchmark reports (100-102), with the
# default many-env-lin preset at 1M steps, scored with the primary score (the mean of the evaluations in the last
# 20 % of training). Run from the repository root; re-running resumes (finished runs are skipped).
#   1. PPO's learning rate (the seed report's Table VI grid, as the initial rate of the preset's linear decay),
#      trained and scored in MuJoCo's source domain: an RL setting is chosen in the simulator, without the target.
#   2. UDR's phi (Table V) and DROID's eta, each on its own engine, scored on that engine's target domain.
set -euo pipefail
COMMON=(--algos ppo --timesteps 1000000 --eval-every-timesteps 25000 --eval-episodes 10 --final-episodes 50
        --n-envs 32 --preset many-env-lin --workers "${WORKERS:-2}" --quiet)
OUT=results/tune_1m_lin

dr-bench tune "${COMMON[@]}" --backend mujoco --eval-domain source --out "$OUT/ppo_lr_mujoco"
LR=$(python -c "import json; print(json.load(open('$OUT/ppo_lr_mujoco/tune.json'))['best']['ppo']['setting']['learning_rate'])")
# the preset's own initial rate needs no override
SET=()
python -c "import sys; sys.exit(0 if abs(float('$LR') - 5e-4) < 1e-12 else 1)" || SET=(--set "learning_rate=lin_$LR")

for ENGINE in mujoco pybullet; do
  dr-bench tune "${COMMON[@]}" "${SET[@]}" --backend "$ENGINE" --param phi=0.5,0.25,0.75 --out "$OUT/udr_$ENGINE"
  dr-bench tune "${COMMON[@]}" "${SET[@]}" --backend "$ENGINE" --param eta=0.5,0.125,0.25,1.0 --out "$OUT/droid_$ENGINE"
done
