# Use the first 1 of the 20 recorded expert trajectories.
num_trajectories: 1
subsample: 1
root: null
