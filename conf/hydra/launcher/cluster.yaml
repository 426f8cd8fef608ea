# SLURM through submitit, for training and evaluation (GPU jobs); docs/cluster.md has the commands:
#   python -m flona.train -m hydra/launcher=cluster hydra.launcher.partition=<p> +experiment=loc_gt trainer=gpu
# Edit the keys here or on the command line (hydra.launcher.<key>=...). Several GPUs or nodes per job (DDP):
#   trainer=ddp trainer.devices=<G> trainer.num_nodes=<N> hydra.launcher.gpus_per_node=<G>
# (nodes and tasks_per_node follow trainer.num_nodes and trainer.devices: one process per GPU, as DDP on SLURM needs).
defaults:
  - submitit_slurm
partition: null          # the SLURM partition (null: the cluster's default)
account: null
qos: null
timeout_min: 240         # the job's time limit, minutes
nodes: ${oc.select:trainer.num_nodes,1}
tasks_per_node: ${oc.select:trainer.devices,1}
gpus_per_node: 1
cpus_per_task: 8         # per process: data.num_workers loader workers and the training process
mem_gb: 32
array_parallelism: 256   # jobs of one multirun running at once
signal_delay_s: 120      # the time-limit / pre-emption signal comes this long before the end: training writes
#                          checkpoints/last.ckpt after the step in progress and the job requeues itself
max_num_timeout: 20      # a job that reaches its time limit goes back to the queue this many times, resuming
setup: null              # shell lines run first in the job, e.g. ["source /path/to/flona/.venv/bin/activate"]
