# TD3 generator (paper V.A: 2x256 ReLU actor and twin critics, as in Fujimoto et al.).
defaults:
  - /schema/rl/td3@_here_
  - _self_
