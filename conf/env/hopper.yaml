# MuJoCo Hopper-v5: survival-based (terminates when it falls).
name: hopper
id: Hopper-v5
max_episode_steps: 1000
budget: 1000000  # env steps per run in the experiment presets
