# @package _global_
# wgail_ppo: the wgan discriminator with the ppo generator, formed from Kostrikov's GAIL as
# in the paper (see docs/provenance.md). `discriminator=` and `rl=` on the command line win.
defaults:
  - override /discriminator: wgan
  - override /rl: ppo
obs_norm_steps: 22528  # Kostrikov's GAIL freezes the observation statistics after 11 rollouts
