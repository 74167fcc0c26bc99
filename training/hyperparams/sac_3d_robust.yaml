# SAC 3D, robust: the robust PPO policy's randomization (training/hyperparams/ppo_3d_robust.yaml's
# `domain:` block, version-2 observation), SAC's algorithm. Keys: training/hyperparams.py.
# Warm start: the actor starts as pentabot3d_robust's (its hidden layers, its mean as SAC's pre-tanh
# mean), frozen while the critic learns its values; then SAC trains actor and critic together.
# On 2 shared cores a from-scratch SAC run did not get near the bench's goal within the session's
# budget (see the card); this file is what the shipped pentabot3d_sac_robust came from.
algo: sac
scenario: 3d
n_envs: 16               # off-policy: few envs, gradient steps matched to the data rate
torch_threads: 1
normalize_obs: false
obs_version: 2
net_arch: [64, 64]       # the robust PPO policy's widths (its actor is copied in); the critics use them too
activation: tanh
init_policy: pentabot3d_robust
actor_warmup_steps: 20000     # critic-only first: SAC's first actor gradients would follow a random critic
domain_ramp_steps: 0          # the copied actor already handles the full ranges
curriculum_from_phase: 3      # and was trained in the last phase: narrow reward widths from the start
checkpoint_every_steps: 100000
domain:
  k_range: 0.2
  k_coil_range: 0.1
  coil_r_range: 0.2
  coil_l_range: 0.3
  mass_range: 0.2
  payload_max: 0.2
  drag_min: 0.6
  drag_max: 1.5
  tilt_deg: 3.0
  coil_pos_mm: 2.0
  noise_max_mm: 1.0
  latency_max_frames: 3
  drop_max: 0.08
  outlier_max: 0.02
  corner_frac: 0.4
  floor_start_frac: 0.1
eval:
  every_steps: 25000
  n_targets: 8
  dwell_s: 2.0
  seed: 12345
  success_weight: 0.05
  extra_scenarios: []
sac:
  learning_rate: 1.0e-4    # a fine-tune: smaller steps than from scratch
  buffer_size: 300000
  learning_starts: 1000    # SB3 acts uniformly at random before this: keep it short with a good actor
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 2        # update-to-data 1/8
  ent_coef: auto_0.01      # start with little entropy weight: the copied policy is precise
  target_entropy: -15.0    # ~0.05 drive noise per coil (the default -5 is ~0.37, too much for a hold)
  log_std_init: -2.5
