# SLURM through submitit (`pip install -e ".[slurm]"`): one CPU core per job (runs use
# threads=1). Every field of Hydra's submitit_slurm launcher can be overridden, e.g.
#   python -m ail.train -m +experiment=table1 hydra/launcher=slurm hydra.launcher.partition=cpu
defaults:
  - submitit_slurm
cpus_per_task: 1
tasks_per_node: 1
mem_gb: 4
timeout_min: 1440  # a 1M-step TD3 run on one core can take a day; PPO runs take hours
array_parallelism: 256
partition: null
