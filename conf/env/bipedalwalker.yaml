# Box2D BipedalWalker-v3: goal-based with a -100 penalty on falling (needs box2d).
name: bipedalwalker
id: BipedalWalker-v3
max_episode_steps: 1600
budget: 2000000  # env steps per run in the experiment presets
