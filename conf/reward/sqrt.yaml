# R8 (paper IV.C): sqrt(D), the concave power reward, range (0, 1).
# D = sigmoid(x), where x is the discriminator's raw output (its logit).
name: sqrt
paper_id: R8
formula: "sqrt(D)"
shape:
  _target_: ail.rewards.sqrt
  _partial_: true
normalize: true
