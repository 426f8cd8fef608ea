# @package _global_
# The modular baseline: ground-truth pose + A* on the floor plan (which does not show the furniture).
defaults:
  - override /pose: gt
experiment: loc_astar_gt
task: none
agent: loc_astar
