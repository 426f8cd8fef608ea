# @package _global_
# One training and one validation batch, no checkpoints or logs kept: checks that everything wires up.
trainer:
  fast_dev_run: true
data:
  num_workers: 0
  val_samples: 8
  batch_size: 4
