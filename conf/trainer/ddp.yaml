# Data-parallel on several devices (GPUs, or CPU processes: trainer.accelerator=cpu trainer.devices=2).
defaults:
  - cpu
  - _self_
accelerator: auto
devices: 2
strategy: ddp
sync_batchnorm: true
