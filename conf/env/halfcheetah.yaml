# MuJoCo HalfCheetah-v5: never terminates, only truncates at the time limit.
name: halfcheetah
id: HalfCheetah-v5
max_episode_steps: 1000
budget: 1000000  # env steps per run in the experiment presets
