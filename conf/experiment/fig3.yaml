# @package _global_
# Paper Fig. 3: 4 algorithms x 8 shapes on bipedalwalker, 5 expert trajectories, 5 seeds.
# GAIL-PPO's 40 jobs are Table I's bipedalwalker jobs (the same config): they live in
# multirun/table1/ and both reports read them; this preset runs the other three algorithms
# (120 jobs).
#   python -m ail.train -m +experiment=table1 env=bipedalwalker   # GAIL-PPO
#   python -m ail.train -m +experiment=fig3                       # WGAIL-PPO, GAIL-TD3, WGAIL-TD3
defaults:
  - override /env: bipedalwalker
experts: 5
# The PPO algorithms run the task's budget (2M steps); the TD3 ones 1M, the shipped experts' own
# TD3 training length. A TD3 job alone runs about 65 steps/s on a core (docs/performance.md), so
# 1M steps cost about 4.3 h of a core, more as a member of a population sharing it.
total_steps: ${ail.by:${rl.name},{ppo:${env.budget},td3:1000000}}
hydra:
  sweep:
    dir: multirun/fig3
  sweeper:
    params:
      algo: wgail_ppo,gail_td3,wgail_td3
      reward: logit,prob,positive_log,negative_log,exp,inverse,square,sqrt
      seed: 0,1,2,3,4
