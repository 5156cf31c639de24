# dr-bench's PPO hyperparameters, in rl-zoo3's format (hyperparams/ppo.yml): one entry per env id.
# Use with rl-zoo3:  OMP_NUM_THREADS=1 python -m rl_zoo3.train --algo ppo --env dr_bench/Hopper-v0 --gym-packages dr_bench \
#                      --conf-file <this file>     (one torch thread: results/rl_zoo3_omp_threads/)
#                      [-params n_steps:256 ...]  (rl-zoo3 picks the entry named by --env, the zoo preset)
# Each entry's id is registered by `import dr_bench` as the same Hopper, so --env dr_bench/Hopper-v0-many-env
# (or any other entry's id) trains with that entry.
# dr-bench train --algo ppo reads it: --preset zoo is the first entry, --preset many-env the second,
# --preset many-env-lin the third (what --n-envs N > 1 selects), --preset many-env-lin-64 the fourth;
# --set KEY=VALUE overrides a key of the entry (--set n_steps=256, as rl-zoo3's -params n_steps:256).

# rl-zoo3's own Hopper-v4 entry (rl_zoo3 2.9.2, hyperparams/ppo.yml), unchanged: the faithful default.
dr_bench/Hopper-v0:
  normalize: true
  n_envs: 1
  policy: 'MlpPolicy'
  n_timesteps: !!float 1e6
  batch_size: 32
  n_steps: 512
  gamma: 0.999
  learning_rate: 9.80828e-05
  ent_coef: 0.00229519
  clip_range: 0.2
  n_epochs: 5
  gae_lambda: 0.99
  max_grad_norm: 0.7
  vf_coef: 0.835671
  policy_kwargs: "dict(
                    log_std_init=-2,
                    ortho_init=False,
                    activation_fn=nn.ReLU,
                    net_arch=dict(pi=[256, 256], vf=[256, 256])
                  )"

# Many envs per policy call (rl_games' EnvPool configs), for a CPU: 32 envs x 64 steps = 2,048 samples per
# update in minibatches of 256, 10 epochs, 256x256 networks with log_std_init -1 (the settings plain SB3 PPO
# learns Hopper-v5 with in 16 envs), and a fused Adam (the same algorithm in one kernel, for a shorter update).
# The learning rate is what dr-bench tune chose over the seed report's PPO grid: results/tune_ppo_1m/.
dr_bench/Hopper-v0-many-env: &many_env
  normalize: true
  n_envs: 32
  policy: 'MlpPolicy'
  n_timesteps: !!float 1e6
  batch_size: 256
  n_steps: 64
  gamma: 0.99
  learning_rate: !!float 5e-4
  ent_coef: 0.0
  clip_range: 0.2
  n_epochs: 10
  gae_lambda: 0.95
  policy_kwargs: "dict(
                    log_std_init=-1,
                    net_arch=dict(pi=[256, 256], vf=[256, 256]),
                    optimizer_kwargs=dict(fused=True)
                  )"

# The many-env entry with rl-zoo3's linear decay of the learning rate, from 5e-4 to 0 at the end of the budget
# (a timestep budget: with an episode budget the schedule stays at 5e-4). The constant rate reaches the same peaks
# and falls back from them: results/ppo_lr_linear_1m/. The constant-rate entry stays under its own name: the 1M-step
# benchmark and tunes were trained with it.
dr_bench/Hopper-v0-many-env-lin:
  <<: *many_env
  learning_rate: lin_5e-4

# The many-env-lin entry with 64 envs x 32 steps (the same 2,048 samples per update from half the policy calls)
# and 8 epochs (64 gradient steps per update, not 80): faster in training steps/s than many-env-lin, but some
# PyBullet seeds never take off: results/ppo_many_env_64x32_e8_1m/.
# With --n-envs N the entry's n_steps stays 32 (N x 32 samples per update).
dr_bench/Hopper-v0-many-env-lin-64:
  <<: *many_env
  n_envs: 64
  n_steps: 32
  n_epochs: 8
  learning_rate: lin_5e-4
