# @package _global_
# gail_ppo: the gan discriminator with the ppo generator, trained as in Kostrikov's GAIL
# (the schema defaults; see docs/provenance.md). `discriminator=` and `rl=` given on the
# command line still win.
defaults:
  - override /discriminator: gan
  - override /rl: ppo
obs_norm_steps: 22528  # Kostrikov's GAIL freezes the observation statistics after 11 rollouts
