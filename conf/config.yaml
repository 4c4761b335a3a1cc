# Primary config: one AIL run. Every group below is a folder of options beside this file.
# Example: python -m ail.train env=walker2d reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4
defaults:
  - base_config
  - env: hopper
  - reward: positive_log
  - discriminator: gan
  - rl: ppo
  - algo: gail_ppo
  - logger: csv
  # A sweep (-m) trains its jobs as populations on every core (ail.population);
  # hydra/launcher=basic runs one job after another in this process, each a population of one.
  - override hydra/launcher: population
  - _self_

seed: 0
experts: 5  # N of the 20 recorded trajectories (paper: 1, 5, 10, 20), as demonstrations.selection picks them
total_steps: 1000000
device: cpu
precision: fp32  # bf16: the updates' hidden-layer matmuls cast to bf16 (ail.networks; opt-in, see README)
threads: 1
absorbing: false  # true: terminated episodes end in a learned absorbing state (DAC, ail.absorbing)
eval:
  interval: 2000
  episodes: 5
  keep_policies: false  # true: also save each evaluated policy to policies/<step>.pt

hydra:
  # A run folder holds what the run wrote itself (config.yaml, metrics.csv, summary.json):
  # Hydra's .hydra/ copies would be rewritten whenever a sweep passes a finished job again.
  output_subdir: null
  callbacks:
    sweep_report:
      _target_: ail.sweep.SweepReport
  run:
    dir: runs/${env.name}/${reward.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${ail.job:${hydra.overrides.task}}  # e.g. env=hopper,reward=sqrt,seed=0
