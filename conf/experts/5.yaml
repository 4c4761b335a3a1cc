# Use the first 5 of the 20 recorded expert trajectories.
num_trajectories: 5
subsample: 1
root: null
