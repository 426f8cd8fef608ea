# @package _global_
# The F3Loc-style localizer: floor-plan depth network trained on frames and floor-plan ray casts.
defaults:
  - override /model: f3loc
  - override /data: localizer
experiment: f3loc
task: localizer
monitor: val/depth_l1
model:
  bin_weight: 0.5          # + the bins' cross-entropy: validation depth error 0.228 m against 0.253, R@0.5 m 33.8 against
#                            27.0 % (71 / 36 frames, p = 0.0009), R@1 m 39.8 against 36.1 (71 / 52, p = 0.10); F3Loc: 0
data:
  frame_stride: 1          # every frame of the default world (~56 k training frames) ...
  frames_per_epoch: 8000   # ... a new draw of 8 k of them every epoch
  augment: true
trainer:
  max_epochs: 9            # 72 k frames seen, 15.5 min here (depth error 0.26 m, R@1 m 37.3 %; 7 epochs: 0.28, 33.4)
  check_val_every_n_epoch: 3   # validation (and the temperature's calibration) takes 30 s: after epochs 3, 6, 9
