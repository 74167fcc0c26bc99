# CrossQ (sb3-contrib) on the 3D Pentabot with Polyak averaging of the actor: crossq_3d.yaml plus
#  - policy_average_steps: an exponential moving average of the actor's weights (and of its batch-renormalization
#    statistics) over the last 20 k env steps, scored beside the actor at each evaluation (policy_average.py).
#    CrossQ's actor jumps between evaluations (20 of 20 targets, then 5); the average moves smoothly and is the
#    better one from ~400 k steps on (docs/experiments/sac3d.md, "Averaging the actor's weights");
#  - the evaluation is the bench's own: 20 targets with a 3 s dwell (on a seed no bench run uses), so best/ is
#    picked on what the bench will see.
#   pentabot train --scenario 3d --config training/hyperparams/crossq_3d_avg.yaml --steps-per-phase 333334 --seed 1
algo: crossq
scenario: 3d
n_envs: 16
torch_threads: 1
normalize_obs: false
obs_version: 2
net_arch: [128, 128]
activation: relu
checkpoint_every_steps: 250000
policy_average_steps: 20000   # each evaluation also scores the actor's weight average; best/ keeps the better
eval:
  every_steps: 25000
  n_targets: 20
  dwell_s: 3.0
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
