checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: "best-{epoch:02d}"
  monitor: ${monitor}
  mode: min
  save_last: true
  save_top_k: 1
progress:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 5
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
