# R7 (paper IV.C): D^2, the convex power reward, range (0, 1).
# D = sigmoid(x), where x is the discriminator's raw output (its logit).
name: square
paper_id: R7
formula: "D^2"
shape:
  _target_: ail.rewards.square
  _partial_: true
normalize: true
