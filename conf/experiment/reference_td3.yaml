# @package _global_
# The TD3 backend's reference row: TD3 with gail_td3's generator settings (20000 uniform steps,
# then an update per env step) on Hopper's true reward divided by the running std of its
# discounted return, as the imitators' rewards are; the task's budget, seeds 0-2 (3 jobs),
# beside the PPO reference row in multirun/reference/ (its folders name the algorithm).
#   python -m ail.train -m +experiment=reference_td3
defaults:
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
      algo: gail_td3
      env: hopper
      seed: 0,1,2
