# @package _global_
# Loc-Diff: Loc-FloDiff with the floor-plan token masked in training and inference (the ablation).
defaults:
  - override /model: loc_diff
  - override /pose: gt
experiment: loc_diff_gt
task: policy
agent: flodiff
