#!/usr/bin/env bash
# The 1M-step benchmark with the default many-env-lin preset, on seeds no tuning used, with each engine's phi and
# eta from its own tuning in results/tune_1m_lin (run results/tune_1m_lin/run.sh first). One folder per engine: a
# folder holds one phi and one eta. Run from the repository root; re-running resumes (finished runs are skipped).
set -euo pipefail
source results/tune_1m_lin/choices.sh
COMMON=(--algos ppo --timesteps 1000000 --eval-every-timesteps 25000 --eval-episodes 10 --final-episodes 50
        --cross-episodes 50 --n-envs 32 --preset many-env-lin --workers "${WORKERS:-2}" --quiet)

run_engine() {  # engine, seeds, configurations
  local engine=$1 seeds=$2 configs=$3
  dr-bench benchmark "${COMMON[@]}" "${SET[@]}" --backends "$engine" --seeds "$seeds" --configs "$configs" \
    --phi "$(best "$TUNE/udr_$engine" phi)" --calib-set "lr=$(best "$TUNE/droid_$engine" eta)" \
    --tuned-in "$TUNE/ppo_lr_mujoco" --tuned-in "$TUNE/udr_$engine" --tuned-in "$TUNE/droid_$engine" \
    --out "results/benchmark_1m_lin/$engine"
}
# In rounds of seeds, so that a stopped grid holds every configuration on the same seeds; the runs and their
# results are the same as in one call.
MUJOCO=lower,upper,udr,udr-torso,droid,droid-rollout,diagnosed
PYBULLET=lower,upper,udr,udr-torso,droid,diagnosed
run_engine mujoco 0,1,2 "$MUJOCO"
run_engine pybullet 0,1,2 "$PYBULLET"
run_engine mujoco 3,4,5 "$MUJOCO"
run_engine pybullet 3,4 "$PYBULLET"
run_engine mujoco 6,7,8,9 "$MUJOCO"
