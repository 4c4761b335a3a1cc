# @package _global_
# Ant's reference row (reference.yaml) with Ant-v5's whole observation: its 27 positions and
# velocities and the 78 contact-force numbers (cfrc_ext) that the presets' ant option leaves
# out, as the paper's Ant-v2 under mujoco-py >= 2.0 reported them as zeros
# (conf/env/ant_without_contact_forces.yaml). What those 78 inputs do to the RL backend.
#   python -m ail.train -m +experiment=contact_forces
defaults:
  - reference
  - override /env: ant
hydra:
  sweep:
    dir: multirun/contact_forces
  sweeper:
    params:
      env: ant
      seed: 0,1,2
