# SLURM through submitit, for CPU jobs: the shards of a world, CPU evaluation; docs/cluster.md has the commands:
#   python -m flona.generate -m hydra/launcher=cluster_cpu world=paper out_dir=<dir> shards=16 shard=$(seq -s, 0 15)
# Edit the keys here or on the command line (hydra.launcher.<key>=...).
defaults:
  - submitit_slurm
partition: null          # the SLURM partition (null: the cluster's default)
account: null
qos: null
timeout_min: 720         # the job's time limit, minutes
nodes: 1
tasks_per_node: 1
gpus_per_node: null
cpus_per_task: ${oc.select:workers,8}   # generate: one per worker process (workers=<n>)
mem_gb: 16
array_parallelism: 64    # jobs of one multirun running at once (shards of a world, evaluations)
signal_delay_s: 120
max_num_timeout: 3       # a shard that reaches its time limit goes back to the queue and resumes scene by scene
setup: null              # shell lines run first in the job, e.g. ["source /path/to/flona/.venv/bin/activate"]
