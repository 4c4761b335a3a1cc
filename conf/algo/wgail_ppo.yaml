# @package _global_
# wgail_ppo: the wgan discriminator with the ppo generator.
# `discriminator=` and `rl=` given on the command line still win.
defaults:
  - override /discriminator: wgan
  - override /rl: ppo
