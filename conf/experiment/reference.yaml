# @package _global_
# Table I's reference row: the RL backend on the true reward. PPO with gail_ppo's generator
# settings (Kostrikov's, the observation statistics frozen after 11 rollouts as there), the
# environment's own reward divided by the running std of its discounted return, as the
# imitators' reward is and as Kostrikov's PPO trains on the true reward (VecNormalize), each
# task's Table I budget, seeds 0-2 (18 jobs). The report shows it beside the zero-action row:
# what the imitators' learner reaches without a discriminator.
#   python -m ail.train -m +experiment=reference
# The TD3 backend's row: TD3 with gail_td3's generator settings (20000 uniform steps, then an
# update per env step) on the same scaled true reward, Hopper, seeds 0-2 (3 jobs, their folders
# naming the algorithm):
#   python -m ail.train -m +experiment=reference algo=gail_td3 env=hopper
defaults:
  - override /algo: gail_ppo
  - override /reward: env
experts: 5
total_steps: ${env.budget}
reward:
  normalize: true
hydra:
  sweep:
    dir: multirun/reference
  sweeper:
    params:
      env: ant_without_contact_forces,bipedalwalker,halfcheetah,hopper,reacher,walker2d
      seed: 0,1,2
