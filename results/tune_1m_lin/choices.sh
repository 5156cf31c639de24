# Sourced by the benchmark scripts: the tunings' choices. best DIR KEY prints a tuning's best value of KEY; SET holds
# the --set that gives PPO the chosen learning rate (none where it is the preset's own 5e-4).
TUNE=results/tune_1m_lin
best() { python -c "import json; print(json.load(open('$1/tune.json'))['best']['ppo']['setting']['$2'])"; }
LR=$(best "$TUNE/ppo_lr_mujoco" learning_rate)
SET=()
python -c "import sys; sys.exit(0 if abs(float('$LR') - 5e-4) < 1e-12 else 1)" || SET=(--set "learning_rate=lin_$LR")
