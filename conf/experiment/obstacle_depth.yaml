# @package _global_
# The obstacle sensor: the localizer's column-depth network trained on depths to the nearest obstacle of the
# traversability map (furniture included), so that a route-cue agent sees what the floor plan leaves out
# (evaluation.obstacles.sensor=network evaluation.obstacles.checkpoint=<run>/checkpoints/last.ckpt).
defaults:
  - override /model: f3loc
  - override /data: localizer
experiment: obstacle_depth
task: localizer
monitor: val/depth_l1
model:
  val_localize_frames: 0       # no matching against floor-plan tables: its depths include furniture
  calibrate_temperature: false
data:
  depth_map: traversability
  frame_stride: 1
  frames_per_epoch: 8000
  augment: true
  close_views: 0             # per training scene, frames rendered near an obstacle (1500: near readings 0.2 m
#                            closer to the truth, no rollout gain on the validation scenes; docs/evaluation.md)
trainer:
  max_epochs: 12             # chosen on the validation scenes: false sightings on plan walls 8.3 % against 13.7 at 6
  check_val_every_n_epoch: 3
