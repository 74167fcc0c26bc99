# PPO on the 2D rig (the paper's 2D controller). Keys: training/hyperparams.py (COMMON_SCHEMA, ALGO_SCHEMAS["ppo"]).
algo: ppo
scenario: 2d
n_envs: 256              # batched numpy envs; one policy forward per 256 env steps
torch_threads: 1         # the machine has 2 cores shared with other work
normalize_obs: false     # the observation builder already normalizes (pentabot.sim.observation)
net_arch: [64, 64]
activation: tanh
checkpoint_every_steps: 1000000
eval:
  every_steps: 500000
  n_targets: 8
  dwell_s: 2.0
  seed: 12345
  success_weight: 0.05
ppo:
  learning_rate: 3.0e-4
  n_steps: 32            # rollout 256 x 32 = 8192 env steps
  batch_size: 2048
  n_epochs: 5
  gamma: 0.99            # 10 ms control period: an effective horizon of ~1 s
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.0
  log_std_init: -1.0
