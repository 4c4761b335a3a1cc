# WGAIL critic: maximizes E_expert[tanh f] - E_policy[tanh f] (the paper's code squashes the
# critic inside its loss); the shapes read f itself as the logit.
name: wgan
critic_squash: tanh
