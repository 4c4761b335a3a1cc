# @package _global_
# Paper Table I: gail_ppo x 8 shapes x 6 tasks x 5 seeds, 5 expert trajectories (240 jobs).
#   python -m ail.train -m +experiment=table1          # populations of 5 on every core
#   python -m ail.train -m +experiment=table1 hydra/launcher=basic   # one job at a time
# Each run trains for its task's `env.budget` steps. Re-running the command resumes it.
defaults:
  - override /algo: gail_ppo
experts: 5
total_steps: ${env.budget}
hydra:
  sweep:
    dir: multirun/table1
  sweeper:
    params:
      env: ant_without_contact_forces,bipedalwalker,halfcheetah,hopper,reacher,walker2d
      reward: logit,prob,positive_log,negative_log,exp,inverse,square,sqrt
      seed: 0,1,2,3,4
