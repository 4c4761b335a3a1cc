# MuJoCo Ant-v5: survival-based (terminates when the torso leaves its height range).
name: ant
id: Ant-v5
max_episode_steps: 1000
budget: 1000000  # env steps per run in the experiment presets
