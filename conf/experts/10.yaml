# Use the first 10 of the 20 recorded expert trajectories.
num_trajectories: 10
subsample: 1
root: null
