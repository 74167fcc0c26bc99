# PPO 3D, robust and adaptive, with a longer memory: ppo_3d_adaptive.yaml (pentabot3d_adaptive's recipe) with the
# version-3 observation, which appends the newest position and the previous action of the 8 control steps
# before the three stacked frames (0.11 s in all). A policy that does not know the camera latency can only
# tell it from how the ball answered its own past actions: the stacked frames cover 30 ms, less than the
# bench's 3-frame latency plus the coils' lag. Trained on training/scenarios/3d_band.toml:
#   pentabot train --scenario training/scenarios/3d_band.toml --config training/hyperparams/ppo_3d_history.yaml \
#     --steps-per-phase 2500000 --seed 7
algo: ppo
scenario: 3d
n_envs: 256
torch_threads: 1
normalize_obs: false
obs_version: 3          # version 2 + 8 control steps of position and action history (observation.py)
load_adapt: 'rate 50 vel 0 clip 0.005 min 0.5 max 3'
net_arch: [64, 64]       # the shipped nominal policy's widths: its actor is the warm start
init_policy: pentabot3d_ppo   # copy its actor (zero weights on the version-2 entries it never had) ...
actor_warmup_steps: 300000   # ... and train the critic alone first, so PPO's first advantages are not noise
domain_ramp_steps: 3000000   # widen the ranges from 0 to full over 3 M steps
activation: tanh
checkpoint_every_steps: 1000000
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
  every_steps: 500000
  n_targets: 8
  dwell_s: 2.0
  seed: 12345
  success_weight: 0.05
  extra_scenarios: []
ppo:
  learning_rate: 3.0e-4
  n_steps: 64              # rollout 256 x 64 = 16384 env steps
  batch_size: 4096
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.0
  log_std_init: -1.6       # the warm-started actor needs less exploration noise
