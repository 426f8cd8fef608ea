# @package _global_
# Naive-FloDiff: learns the pose with the head f_p and conditions on its own prediction.
defaults:
  - override /model: naive_flodiff
  - override /pose: gt        # not used by the policy: it estimates its own pose
experiment: naive
task: policy
agent: flodiff
