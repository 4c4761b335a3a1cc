# @package _global_
# The README's first sweep on record, in a folder of its own:
#   python -m ail.train reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4
# composes the same five configs (hopper, WGAIL-TD3, R8 sqrt, 5 expert trajectories, 1M steps:
# the defaults; tests/test_record.py checks it) into multirun/sweeps/; this preset writes them
# to multirun/headline/ (5 jobs):
#   python -m ail.train -m +experiment=headline
defaults:
  - override /reward: sqrt
  - override /algo: wgail_td3
hydra:
  sweep:
    dir: multirun/headline
  sweeper:
    params:
      seed: 0,1,2,3,4
