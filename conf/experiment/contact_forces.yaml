# @package _global_
# Ant's reference row (reference.yaml) without contact forces in the observation. Ant-v5
# observes cfrc_ext, 78 of its 105 numbers, which the paper's Ant-v2 reported as zeros under
# mujoco-py >= 2.0 (gymnasium's Ant notes); the reward is unchanged (v5 always charges the
# contact cost). Whether the RL backend's shortfall on Ant-v5 comes from those 78 inputs.
#   python -m ail.train -m +experiment=contact_forces
defaults:
  - reference
  - override /env: ant
env:
  kwargs:
    include_cfrc_ext_in_observation: false
hydra:
  sweep:
    dir: multirun/contact_forces
  sweeper:
    params:
      env: ant
      seed: 0,1,2
