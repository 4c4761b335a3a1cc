# R6 (paper IV.C): -1 / D, the inverse proportional reward, range (-inf, -1); logit clamped at -30.
# D = sigmoid(x), where x is the discriminator's raw output (its logit).
name: inverse
paper_id: R6
formula: "-1 / D"
shape:
  _target_: ail.rewards.inverse
  _partial_: true
normalize: true
