# SLURM through submitit (`pip install -e ".[slurm]"`; docs/slurm.md): one CPU core per job
# (runs use threads=1). Every field of Hydra's submitit_slurm launcher can be overridden, e.g.
#   python -m ail.train -m +experiment=table1 hydra/launcher=slurm hydra.launcher.partition=cpu
defaults:
  - submitit_slurm
cpus_per_task: 1
tasks_per_node: 1
mem_gb: 4
timeout_min: 1440  # fits every preset's jobs; docs/slurm.md lists their hours and shorter limits
array_parallelism: 256
# SLURM sends USR2 signal_delay_s before a job's time limit (and on preemption where the cluster
# sets PreemptParameters=send_user_signal; SIGTERM otherwise): the run then checkpoints its current
# step and submitit requeues the job, which resumes from there (docs/slurm.md; make test-slurm).
signal_delay_s: 120
max_num_timeout: 3  # requeues after reaching timeout_min (preemptions requeue regardless)
partition: null
