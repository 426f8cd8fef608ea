checkpoint:               # the best epoch (lowest ${monitor})
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: "best-{epoch:02d}"
  monitor: ${monitor}
  mode: min
  save_last: false        # Lightning's save_last writes last.ckpt only when a best checkpoint is written
  save_top_k: 1
last_checkpoint:          # checkpoints/last.ckpt after every epoch (what resuming reads)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: last
  enable_version_counter: false
progress:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 5
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
