# @package _global_
# gail_td3: the gan discriminator with the td3 generator.
# `discriminator=` and `rl=` given on the command line still win.
defaults:
  - override /discriminator: gan
  - override /rl: td3
