# SAC on the 2D rig (for the algorithm comparison; the paper used PPO in 2D).
algo: sac
scenario: 2d
n_envs: 16
torch_threads: 1
normalize_obs: false
net_arch: [128, 128]
activation: relu
checkpoint_every_steps: 250000
eval:
  every_steps: 50000
  n_targets: 8
  dwell_s: 2.0
  seed: 12345
  success_weight: 0.05
sac:
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99           # 10 ms control period: an effective horizon of ~1 s
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  log_std_init: -3.0
