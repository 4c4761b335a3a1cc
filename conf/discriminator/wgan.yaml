# WGAIL critic: maximizes E_expert[f] - E_policy[f]; the shapes read f as the logit.
name: wgan
