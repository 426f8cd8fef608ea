_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
num_nodes: 1                           # machines, each with `devices` processes (DDP across nodes: trainer=ddp)
max_epochs: 12
max_steps: -1
precision: 32-true
log_every_n_steps: 10
check_val_every_n_epoch: 1
gradient_clip_val: null
deterministic: false
reload_dataloaders_every_n_epochs: 1   # new shuffle and segments every epoch (the stream reads the epoch)
enable_model_summary: true
default_root_dir: ${run_dir}
