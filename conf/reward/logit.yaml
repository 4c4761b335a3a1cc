# R1 (paper IV.C): x = log D - log(1 - D), the combination (neutral) reward, range (-inf, inf).
# D = sigmoid(x), where x is the discriminator's raw output (its logit).
name: logit
paper_id: R1
formula: "x = log D - log(1 - D)"
shape:
  _target_: ail.rewards.logit
  _partial_: true
normalize: true
