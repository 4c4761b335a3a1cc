env:
  name: hopper
  id: Hopper-v5
  max_episode_steps: 1000
  budget: 1000000
  kwargs: {}
reward:
  name: env
  paper_id: ''
  formula: r_env
  shape: null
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
  start_steps: 20000
  epoch_over: expert
  epochs: 50
  warmup_updates: 10
  warmup_epochs: 100
  critic_squash: none
  normalize_observations: false
rl:
  name: td3
  hidden_sizes:
  - 256
  - 256
  lr: 0.0003
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  policy_noise: 0.2
  noise_clip: 0.5
  actor_delay: 2
  exploration_noise: 0.1
  start_steps: 20000
  buffer_size: 1000000
  steps_per_batch: 64
  updates_per_step: 1.0
experts: 5
demonstrations:
  selection: first
  subsample: 1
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
seed: 1
total_steps: 1000000
device: cpu
precision: fp32
threads: 1
obs_norm_steps: null
absorbing: false
output_dir: multirun/reference/algo=gail_td3,env=hopper,seed=1
