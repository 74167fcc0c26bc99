# CrossQ 3D, robust: crossq_3d_avg.yaml (CrossQ from scratch, the actor's weight average scored beside
# it) trained under the robustness bench's randomization (ppo_3d_robust.yaml's `domain:` block, noise
# and latency included, widened from 0 over the first 300 k env steps) with the adaptive load gain in
# the loop, as the exported policy runs it. Each evaluation scores the nominal rig and a worse camera
# (training/scenarios/3d_camera_hard.toml) and charges wall contact, so best/ is picked on both.
#   pentabot train --scenario 3d --config training/hyperparams/crossq_3d_robust.yaml --steps-per-phase 333334 --seed 1
algo: crossq
scenario: 3d
n_envs: 16
torch_threads: 1
normalize_obs: false
obs_version: 2
net_arch: [128, 128]
activation: relu
load_adapt: 'rate 50 vel 0 clip 0.005 min 0.5 max 3'
domain_ramp_steps: 300000
checkpoint_every_steps: 250000
policy_average_steps: 20000
domain:
  k_range: 0.2             # k +-20 % on all coils ...
  k_coil_range: 0.1        # ... and +-10 % scatter per coil
  coil_r_range: 0.2
  coil_l_range: 0.3
  mass_range: 0.2
  payload_max: 0.2         # at most +20 % of the ball's mass (the 1 g transport is +125 %: unseen)
  drag_min: 0.6
  drag_max: 1.5
  tilt_deg: 3.0
  coil_pos_mm: 2.0
  noise_max_mm: 1.0
  latency_max_frames: 3
  drop_max: 0.08
  outlier_max: 0.02
  corner_frac: 0.4         # 40 % of plant draws at an end of the range: the bench tests the ends
  floor_start_frac: 0.1
eval:
  every_steps: 25000
  n_targets: 20
  dwell_s: 3.0
  seed: 12345
  success_weight: 0.05
  contact_step_cost: 0.002
  extra_scenarios: [training/scenarios/3d_camera_hard.toml]
crossq:
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  target_entropy: -10.0
  log_std_init: -3.0
  policy_delay: 3
  critic_net_arch: [256, 256]
  batch_norm_momentum: 0.01
  renorm_warmup_steps: 10000
