# @package _global_
# The budget question: the paper states no budget; Kostrikov's GAIL command trains 10M steps
# with the learning rate decaying over those 10M. GAIL-PPO at 10M steps with a 10M-step
# decay, read at 1M, 3M and 10M: halfcheetah R3 and R4, seeds 0 and 1 (4 jobs), and walker2d
# and ant R3, seed 0 (command-line values replace the preset's; same folder):
#   python -m ail.train -m +experiment=budget
#   python -m ail.train -m +experiment=budget env=walker2d reward=positive_log seed=0
#   python -m ail.train -m +experiment=budget env=ant_without_contact_forces reward=positive_log seed=0
defaults:
  - override /algo: gail_ppo
experts: 5
total_steps: 10000000
rl:
  lr_horizon: 10000000
hydra:
  sweep:
    dir: multirun/budget
  sweeper:
    params:
      env: halfcheetah
      reward: positive_log,negative_log
      seed: 0,1
