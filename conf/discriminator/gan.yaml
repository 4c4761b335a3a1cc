# GAIL discriminator: binary cross-entropy, expert label 1, so sigmoid(x) = P(expert).
name: gan
