# @package _global_
# The F3Loc-style localizer: floor-plan depth network trained on frames and floor-plan ray casts.
defaults:
  - override /model: f3loc
  - override /data: localizer
experiment: f3loc
task: localizer
monitor: val/depth_l1
