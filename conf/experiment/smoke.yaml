# @package _global_
# The presets' code paths at a tiny budget: 4 algorithms x 2 shapes on hopper, 1 seed (8 jobs,
# a minute or two each on one core; TD3 and its discriminator learn for the last 4576 steps,
# after the presets' 20000 random ones).
#   python -m ail.train -m +experiment=smoke hydra/launcher=joblib
total_steps: 24576
eval:
  interval: 8192
  episodes: 2
checkpoint:
  interval: 8192
discriminator:
  warmup_updates: 1
hydra:
  sweep:
    dir: multirun/smoke
  sweeper:
    params:
      algo: gail_ppo,wgail_ppo,gail_td3,wgail_td3
      reward: positive_log,logit
