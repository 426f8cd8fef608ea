# @package _global_
# The F3Loc-style localizer: floor-plan depth network trained on frames and floor-plan ray casts.
defaults:
  - override /model: f3loc
  - override /data: localizer
experiment: f3loc
task: localizer
monitor: val/depth_l1
data:
  frame_stride: 8          # every 8th frame (0.36 m apart): ~7 k training frames of the default world
trainer:
  max_epochs: 3            # about 6 minutes on a 2-core CPU; raise both for a better localizer
