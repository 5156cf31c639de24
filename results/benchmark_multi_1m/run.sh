#!/usr/bin/env bash
# The multi-effect scenario (dr_bench/domain/scenarios.py: the seed's torso, motors at 0.7 of their gear, hinge
# damping x3, one step of action delay) at 1M steps: lower, upper, udr, droid, diagnosed, diagnosed-dr on both
# engines, 5 held-out seeds each, with the settings the seed scenario's tunings chose (results/tune_1m_lin: run
# results/tune_1m_lin/run.sh first). One folder per engine, as results/benchmark_1m_lin. Re-running resumes.
set -euo pipefail
source results/tune_1m_lin/choices.sh
for ENGINE in mujoco pybullet; do
  dr-bench benchmark --scenario multi --algos ppo --timesteps 1000000 --eval-every-timesteps 25000 --eval-episodes 10 \
    --final-episodes 50 --cross-episodes 50 --n-envs 32 --preset many-env-lin --workers "${WORKERS:-2}" --quiet "${SET[@]}" \
    --backends "$ENGINE" --seeds 0,1,2,3,4 --configs lower,upper,udr,droid,diagnosed,diagnosed-dr \
    --phi "$(best "$TUNE/udr_$ENGINE" phi)" --calib-set "lr=$(best "$TUNE/droid_$ENGINE" eta)" \
    --tuned-in "$TUNE/ppo_lr_mujoco" --tuned-in "$TUNE/udr_$ENGINE" --tuned-in "$TUNE/droid_$ENGINE" \
    --out "results/benchmark_multi_1m/$ENGINE"
done
