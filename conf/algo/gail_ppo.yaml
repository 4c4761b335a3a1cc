# @package _global_
# gail_ppo: the gan discriminator with the ppo generator.
# `discriminator=` and `rl=` given on the command line still win.
defaults:
  - override /discriminator: gan
  - override /rl: ppo
