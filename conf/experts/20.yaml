# Use the first 20 of the 20 recorded expert trajectories.
num_trajectories: 20
subsample: 1
root: null
