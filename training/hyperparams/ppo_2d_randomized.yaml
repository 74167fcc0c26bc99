# PPO 2D with domain randomization (mass, k, coil R): for the robustness and transport experiments.
algo: ppo
scenario: 2d
n_envs: 256
torch_threads: 1
normalize_obs: false
net_arch:
- 64
- 64
activation: tanh
checkpoint_every_steps: 1000000
eval:
  every_steps: 500000
  n_targets: 8
  dwell_s: 2.0
  seed: 12345
  success_weight: 0.05
ppo:
  learning_rate: 0.0003
  n_steps: 32
  batch_size: 2048
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.0
  log_std_init: -1.0
randomize:
  mass: 0.25
  k: 0.1
  coil_r: 0.1
  coil_l: 0.0
  drag: 0.0
