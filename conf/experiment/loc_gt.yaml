# @package _global_
# Loc-FloDiff conditioned on the ground-truth pose.
defaults:
  - override /model: loc_flodiff
  - override /pose: gt
experiment: loc_gt
task: policy
agent: flodiff
