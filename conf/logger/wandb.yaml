# Also log to Weights & Biases; offline by default (`logger.mode=online` to sync).
name: wandb
project: ail
mode: null  # $WANDB_MODE when set, else offline; `logger.mode=online` to sync
