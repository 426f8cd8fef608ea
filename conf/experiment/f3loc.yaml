# @package _global_
# The F3Loc-style localizer: floor-plan depth network trained on frames and floor-plan ray casts.
defaults:
  - override /model: f3loc
  - override /data: localizer
experiment: f3loc
task: localizer
monitor: val/depth_l1
data:
  frame_stride: 1          # every frame of the default world (~56 k training frames) ...
  frames_per_epoch: 8000   # ... a new draw of 8 k of them every epoch
  augment: true
trainer:
  max_epochs: 7            # 56 k frames seen, 13.6 min here (5 epochs: depth error 0.34 m, R@1 m 31.4 %; 7: 0.28, 33.4)
