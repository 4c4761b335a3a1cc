# @package _global_
# The learning check `precision=bf16` passes before it becomes a default for TD3: TD3 on
# Hopper's true reward for 300k steps, fp32 against bf16, 3 seeds each (6 jobs).
#   python -m ail.train -m +experiment=bf16_check
#   python -m ail.report multirun/bf16_check --out multirun/bf16_check/report
defaults:
  - override /algo: gail_td3
  - override /reward: env
total_steps: 300000
hydra:
  sweep:
    dir: multirun/bf16_check
  sweeper:
    params:
      precision: fp32,bf16
      seed: 0,1,2
