env:
  name: ant
  id: Ant-v5
  max_episode_steps: 1000
  budget: 1000000
  kwargs:
    include_cfrc_ext_in_observation: false
reward:
  name: positive_log
  paper_id: R3
  formula: -log(1 - D)
  shape:
    _target_: ail.rewards.positive_log
    _partial_: true
  normalize: true
discriminator:
  name: gan
  hidden_sizes:
  - 100
  - 100
  lr: 0.0003
  gradient_penalty: 10.0
  batch_size: 128
  update_every: 2048
  start_steps: 0
  epoch_over: min
  epochs: 5
  warmup_updates: 10
  warmup_epochs: 100
  critic_squash: none
  normalize_observations: true
rl:
  name: ppo
  hidden_sizes:
  - 64
  - 64
  rollout_steps: 2048
  epochs: 10
  minibatches: 32
  lr: 0.0003
  anneal_lr: true
  lr_horizon: 10000000
  gamma: 0.99
  gae_lambda: 0.95
  clip_epsilon: 0.2
  value_coef: 0.5
  clip_value_loss: true
  entropy_coef: 0.0
  max_grad_norm: 0.5
experts: 5
demonstrations:
  selection: random
  subsample: 20
  root: null
eval:
  interval: 2000
  episodes: 5
  keep_policies: false
logger:
  name: csv
  project: ail
  group: null
  mode: null
  log_every: 10000
checkpoint:
  interval: 50000
  replay_buffer: true
  portable_dir: null
  every_minutes: 15.0
seed: 0
total_steps: 10000000
device: cpu
precision: fp32
threads: 1
obs_norm_steps: 22528
absorbing: false
output_dir: multirun/budget/env=ant_without_contact_forces,reward=positive_log,seed=0
