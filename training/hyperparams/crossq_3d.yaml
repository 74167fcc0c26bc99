# CrossQ (sb3-contrib) on the 3D Pentabot: SAC without target networks, batch renormalization in
# actor and critic, which lets an update-to-data ratio of 1 learn fast. Keys: training/hyperparams.py
# (ALGO_SCHEMAS["crossq"]).
algo: crossq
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
crossq:
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 2        # UTD 1/8 like the SAC file: on 2 shared cores each update costs more than 8 env steps
  ent_coef: auto
  target_entropy: -10.0
  log_std_init: -3.0
  policy_delay: 3
  critic_net_arch: [256, 256]   # narrower than the paper's 2048: one CPU thread
  batch_norm_momentum: 0.01
  renorm_warmup_steps: 10000
