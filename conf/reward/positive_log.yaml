# R3 (paper IV.C): -log(1 - D), the positive logarithmic reward, range (0, inf).
# D = sigmoid(x), where x is the discriminator's raw output (its logit).
name: positive_log
paper_id: R3
formula: "-log(1 - D)"
shape:
  _target_: ail.rewards.positive_log
  _partial_: true
normalize: true
