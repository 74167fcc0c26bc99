# SAC 3D, robust: the robust PPO policy's randomization (training/hyperparams/ppo_3d_robust.yaml's
# `domain:` block, version-2 observation), SAC's algorithm. Keys: training/hyperparams.py.
# Warm start: the actor starts as pentabot3d_robust's (its hidden layers, its mean as SAC's pre-tanh
# mean: 20/20 on the bench as copied), frozen while the critic learns; then SAC trains both.
# Status (docs/experiments/sac3d.md): NOT shipped. In three tries on 2 loaded cores (20-40 k critic-only
# steps, UTD 1/8 and 1/2, actor step 3e-4, 1e-4 and 1e-5) the first 10 k env steps of actor updates
# took the policy from 20/20 to 0/8 every time: the critic (Q ~0.3, far below the returns) was not
# converged, and its action gradient moved the actor. A longer critic warm-up is the next thing to try.
algo: sac
scenario: 3d
n_envs: 16               # off-policy: few envs, gradient steps matched to the data rate
torch_threads: 1
normalize_obs: false
obs_version: 2
net_arch: [64, 64]       # the robust PPO policy's widths (its actor is copied in); the critics use them too
activation: tanh
init_policy: pentabot3d_robust
actor_warmup_steps: 20000     # critic-only first (10 k gradient steps at UTD 1/2)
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
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 1000    # SB3 acts uniformly at random before this: keep it short with a good actor
  batch_size: 256
  tau: 0.02               # faster value propagation into the target critic
  gamma: 0.98             # horizon ~0.5 s: quicker to learn
  train_freq: 1
  gradient_steps: 8        # update-to-data 1/2: the critic must catch up with a policy that already works
  ent_coef: auto_0.01      # start with little entropy weight: the copied policy is precise
  target_entropy: -10.0    # ~0.1 drive noise per coil (the default -5 is ~0.37, too much for a hold)
  actor_lr_scale: 0.03     # actor steps 1e-5: at the full rate the first 10 k actor updates wrecked the copied
                           # policy twice (the critic's action gradient is noise this early)
  log_std_init: -2.0       # ~0.14 noise: diverse enough actions for the critic; PPO trained it with ~0.2
