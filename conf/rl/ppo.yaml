# PPO generator (paper V.A: 2x64 tanh actor and critic; Kostrikov's MuJoCo settings).
defaults:
  - /schema/rl/ppo@_here_
  - _self_
