# @package _global_
# gail_td3: the gan discriminator with the td3 generator, trained as in the paper's own TD3 code
# (DOIL; see docs/provenance.md). `discriminator=` on the command line wins; `rl=ppo` fails
# (`rl.start_steps` is TD3's): the PPO algorithms are their own presets.
defaults:
  - override /discriminator: gan
  - override /rl: td3
rl:
  start_steps: 20000  # uniform actions, then learning (DOIL; official TD3: 25000)
discriminator:
  start_steps: ${rl.start_steps}  # first trained once TD3 learns
  epoch_over: expert  # one pass over the expert data per epoch, a fresh replay batch each
  epochs: 50
  warmup_epochs: 100
  warmup_updates: 10
  normalize_observations: false  # DOIL's discriminator reads raw observations
demonstrations:
  selection: first
  subsample: 1
