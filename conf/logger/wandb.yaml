# Also log to Weights & Biases; offline by default (`logger.mode=online` to sync).
name: wandb
project: ail
mode: offline
