# CrossQ 3D, the settling fine-tune: crossq_3d.yaml's networks, continued with a fifth of its step size so a
# policy that has learned the task stops jumping between evaluations, and judged on the bench's own switches
# (20 targets, 3 s dwell, on a seed no bench run uses) so best/ is what the bench will see.
#   pentabot train --scenario 3d --from runs/3d-crossq-<run>/best --config training/hyperparams/crossq_3d_settle.yaml
#       --steps 100000 --seed 1
# The source's replay buffer comes along although its rewards are the curriculum's earlier phases (the source
# stopped at 577 k of crossq_3d.yaml's 1 M steps, in phase 2): with an empty one, filled by the good policy, the
# critic had never seen a fall and the actor collapsed to the floor within 20 k steps of its release (tried with
# a 30 k-step critic-only warm-up, sac3d.md). No warm-up: the actor learns from the first step.
algo: crossq
scenario: 3d
n_envs: 16
torch_threads: 1
normalize_obs: false
obs_version: 2
net_arch: [128, 128]
activation: relu
checkpoint_every_steps: 250000
finetune_replay: always
eval:
  every_steps: 25000
  n_targets: 20
  dwell_s: 3.0
  seed: 12345
  success_weight: 0.05
crossq:
  learning_rate: 2.0e-4
  buffer_size: 300000
  learning_starts: 0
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
