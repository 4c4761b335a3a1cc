# @package _global_
# The absorbing-state ablation (DAC's remedy for the biases of termination, paper IV.A-B): hopper,
# GAIL-PPO, 5 expert trajectories, Table I's budget, all 8 shapes x seeds 0-2 with
# absorbing=true (24 jobs). The absorbing=false cells are Table I's own hopper jobs
# (multirun/table1/), not rerun; `make results` sets them side by side in absorbing.md.
#   python -m ail.train -m +experiment=absorbing
#   python -m ail.train -m +experiment=absorbing env=walker2d              # then walker2d
#   python -m ail.train -m +experiment=absorbing algo=gail_td3 reward=positive_log,negative_log
defaults:
  - override /algo: gail_ppo
experts: 5
total_steps: ${env.budget}
absorbing: true
hydra:
  sweep:
    dir: multirun/absorbing
  sweeper:
    params:
      algo: gail_ppo
      env: hopper
      reward: logit,prob,positive_log,negative_log,exp,inverse,square,sqrt
      seed: 0,1,2
