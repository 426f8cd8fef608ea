# Offline unless the user turns it on: logger.wandb.offline=false (after `wandb login`).
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${run_dir}
  project: flona
  name: ${experiment}
  offline: true
  log_model: false
