# R5 (paper IV.C): exp(D), the exponential reward, range (1, e).
# D = sigmoid(x), where x is the discriminator's raw output (its logit).
name: exp
paper_id: R5
formula: "exp(D)"
shape:
  _target_: ail.rewards.exp
  _partial_: true
normalize: true
