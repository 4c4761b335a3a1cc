# R4 (paper IV.C): log D, the negative logarithmic reward, range (-inf, 0).
# D = sigmoid(x), where x is the discriminator's raw output (its logit).
name: negative_log
paper_id: R4
formula: "log D"
shape:
  _target_: ail.rewards.negative_log
  _partial_: true
normalize: true
