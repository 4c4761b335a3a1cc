# MuJoCo Reacher-v5: goal-based with a per-step distance penalty; fixed 50-step episodes.
name: reacher
id: Reacher-v5
max_episode_steps: 50
budget: 500000  # env steps per run in the experiment presets
