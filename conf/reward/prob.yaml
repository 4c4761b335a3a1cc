# R2 (paper IV.C): D, the probability reward, range (0, 1).
# D = sigmoid(x), where x is the discriminator's raw output (its logit).
name: prob
paper_id: R2
formula: "D"
shape:
  _target_: ail.rewards.prob
  _partial_: true
normalize: true
