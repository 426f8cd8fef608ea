# Data-parallel on several devices (GPUs, or CPU processes: trainer.accelerator=cpu trainer.devices=2), and on
# several machines with trainer.num_nodes=<N> (a SLURM job of N nodes: hydra/launcher=cluster, docs/cluster.md).
defaults:
  - cpu
  - _self_
accelerator: auto
devices: 2
strategy: ddp
sync_batchnorm: true
