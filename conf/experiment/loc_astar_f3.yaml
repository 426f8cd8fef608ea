# @package _global_
# The modular baseline with the localizer's pose + A* on the floor plan.
defaults:
  - override /pose: localizer
experiment: loc_astar_f3
task: none
agent: loc_astar
