# @package _global_
# The presets' code paths at a tiny budget: 4 algorithms x 2 shapes on hopper, 1 seed (8 jobs,
# under a minute each on one core; TD3 learns for the last 2288 steps, after its 10000 random).
#   python -m ail.train -m +experiment=smoke hydra/launcher=joblib
total_steps: 12288
eval:
  interval: 4096
  episodes: 2
checkpoint:
  interval: 4096
discriminator:
  warmup_updates: 1
hydra:
  sweep:
    dir: multirun/smoke
  sweeper:
    params:
      algo: gail_ppo,wgail_ppo,gail_td3,wgail_td3
      reward: positive_log,logit
