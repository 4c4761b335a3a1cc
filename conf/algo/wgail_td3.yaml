# @package _global_
# wgail_td3: the wgan discriminator with the td3 generator.
# `discriminator=` and `rl=` given on the command line still win.
defaults:
  - override /discriminator: wgan
  - override /rl: td3
