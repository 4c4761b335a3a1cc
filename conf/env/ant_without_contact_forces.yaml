# Ant-v5 as the paper's Ant-v2 saw it: its observation without the 78 contact-force numbers
# (cfrc_ext), which Ant-v2 under mujoco-py >= 2.0 reported as zeros (gymnasium's Ant notes).
# The reward is ant's (v5 always charges the contact cost); the demonstrations are ant's,
# their observations cut to these 27 columns (ail.envs.recorded_features). Table I's Ant
# column: with the contact forces, PPO on the true reward ends at 0.11 in 1M steps
# (multirun/contact_forces/), without them at 0.63 (multirun/reference/).
defaults:
  - ant
  - _self_
kwargs:
  include_cfrc_ext_in_observation: false
