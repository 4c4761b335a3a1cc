# @package _global_
# Paper Fig. 2: gail_ppo x 8 shapes x 6 tasks x experts 1, 10, 20 x 5 seeds (720 jobs);
# the experts=5 column is Table I's sweep.
#   python -m ail.train -m +experiment=fig2            # populations of 5 on every core
#   python -m ail.train -m +experiment=fig2 hydra/launcher=basic     # one job at a time
defaults:
  - override /algo: gail_ppo
total_steps: ${env.budget}
hydra:
  sweep:
    dir: multirun/fig2
  sweeper:
    params:
      env: ant_without_contact_forces,bipedalwalker,halfcheetah,hopper,reacher,walker2d
      reward: logit,prob,positive_log,negative_log,exp,inverse,square,sqrt
      experts: 1,10,20
      seed: 0,1,2,3,4
