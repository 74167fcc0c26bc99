# TQC (sb3-contrib) on the 3D Pentabot: SAC with quantile critics, the top quantiles dropped from the
# target against the critic's overestimation. Keys: training/hyperparams.py (ALGO_SCHEMAS["tqc"]).
algo: tqc
scenario: 3d
n_envs: 16
torch_threads: 1
normalize_obs: false
obs_version: 2
net_arch: [128, 128]
activation: relu
checkpoint_every_steps: 250000
eval:
  every_steps: 25000
  n_targets: 8
  dwell_s: 2.0
  seed: 12345
  success_weight: 0.05
tqc:
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 2        # update-to-data ratio 1/8 (2 gradient steps per 16 env steps): updates are the cost
  ent_coef: auto
  target_entropy: -10.0    # 2 x the default -n_coils: a hold wants small drive noise
  log_std_init: -3.0
  n_quantiles: 25
  n_critics: 2
  top_quantiles_to_drop_per_net: 2
