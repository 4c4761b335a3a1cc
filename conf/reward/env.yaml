# The environment's own reward: plain RL, no discriminator (used to train the experts).
name: env
paper_id: ""
formula: "r_env"
shape: null
normalize: false
