# A SLURM cluster through submitit: python -m flona.train -m hydra/launcher=cluster hydra.launcher.partition=<p> ...
defaults:
  - submitit_slurm
timeout_min: 240
gpus_per_node: 1
tasks_per_node: 1
cpus_per_task: 8
mem_gb: 32
nodes: 1
