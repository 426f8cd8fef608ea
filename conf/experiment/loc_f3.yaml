# @package _global_
# Loc-FloDiff conditioned on the F3Loc-style localizer's pose (pose.checkpoint=<f3loc run>/checkpoints/last.ckpt).
defaults:
  - override /model: loc_flodiff
  - override /pose: localizer
experiment: loc_f3
task: policy
agent: flodiff
