# SAC 3D, robust: the robust PPO policy's randomization (training/hyperparams/ppo_3d_robust.yaml's
# `domain:` block, version-2 observation), SAC's algorithm. Keys: training/hyperparams.py.
# How it trains (pentabot.training.regularized_sac, docs/experiments/sac3d.md):
# 1. warm start: the actor starts as pentabot3d_robust's (its hidden layers, its mean as SAC's pre-tanh mean:
#    20/20 on the bench as copied); a frozen copy of it is kept as the BC reference;
# 2. critic pre-training: for actor_warmup_steps the actor is frozen and acts (with its small noise) from the
#    first step; only the critics learn, at critic_warmup_gradient_steps per VecEnv step, until Q matches the
#    discounted returns (the q check lines and qcheck.csv);
# 3. SAC fine-tuning with a behaviour-cloning pull toward the copy (TD3+BC normalization), decaying.
# Without 2 and 3, three earlier tries collapsed from 20/20 to 0/8 within 10 k env steps of actor updates.
# The shipped pentabot3d_sac started from the pentabot3d_robust of commit d592a60 (trained on raw detections);
# the one shipped since is the tracker fine-tune (its card): `git show d592a60:pentabot/policies/pentabot3d_robust.onnx`.
algo: sac
scenario: 3d
n_envs: 16               # off-policy: few envs, gradient steps matched to the data rate
torch_threads: 1
normalize_obs: false
obs_version: 2
net_arch: [64, 64]       # the robust PPO policy's widths (its actor is copied in); the critics use them too
activation: tanh
init_policy: pentabot3d_robust
actor_warmup_steps: 100000    # critic-only first: 200 k critic gradient steps at critic UTD 2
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
  best_from_steps: 100000  # = actor_warmup_steps: the shipped best must come from SAC's actor updates
sac:
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 2000    # no updates before this; the actions are the copied actor's (start_actions)
  start_actions: policy    # not SB3's uniform random actions: they drop the ball and fill the buffer with falls
  batch_size: 256
  tau: 0.02               # faster value propagation into the target critic
  gamma: 0.98             # horizon ~0.5 s: quicker to learn
  train_freq: 1
  gradient_steps: 8        # update-to-data 1/2 once the actor trains
  critic_warmup_gradient_steps: 32  # critic UTD 2 while the actor is frozen (critic-only steps are cheap)
  ent_coef: auto_0.01      # start with little entropy weight: the copied policy is precise
  target_entropy: -10.0    # ~0.1 drive noise per coil (the default -5 is ~0.37, too much for a hold)
  actor_lr_scale: 0.1      # actor steps 3e-5 (critic 3e-4): the actor refines a working policy
  bc_weight_start: 30.0    # BC weight at the release: SAC's loss is divided by mean |Q| (TD3+BC), so 30 keeps the
                           # actions within ~0.01 of the copy's where the critic's action gradient is ~10 % of |Q|
  bc_weight_end: 3.0       # ... decaying geometrically to 3 over bc_decay_steps env steps
  bc_decay_steps: 300000
  q_report_every_steps: 10000  # print Q(s,a) next to the discounted returns collected (critic convergence)
  log_std_init: -2.0       # ~0.14 noise: diverse enough actions for the critic; PPO trained it with ~0.2
