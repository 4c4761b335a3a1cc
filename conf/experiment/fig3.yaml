# @package _global_
# Paper Fig. 3: 4 algorithms x 8 shapes on bipedalwalker, 5 expert trajectories, 5 seeds
# (160 jobs).
#   python -m ail.train -m +experiment=fig3
defaults:
  - override /env: bipedalwalker
experts: 5
total_steps: ${env.budget}
hydra:
  sweep:
    dir: multirun/fig3
  sweeper:
    params:
      algo: gail_ppo,wgail_ppo,gail_td3,wgail_td3
      reward: logit,prob,positive_log,negative_log,exp,inverse,square,sqrt
      seed: 0,1,2,3,4
