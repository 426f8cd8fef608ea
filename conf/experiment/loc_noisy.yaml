# @package _global_
# Loc-FloDiff(GT) driven with Gaussian pose noise: pose.noise_std metres (sweep it with -m).
defaults:
  - override /model: loc_flodiff
  - override /pose: noisy
experiment: loc_noisy
task: policy
agent: flodiff
