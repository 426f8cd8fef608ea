# The default: sized for a 2-core machine (see the README for its time and disk use).
defaults:
  - base
  - _self_
name: small
scenes: {small: 6, medium: 16, large: 10}
test_fraction: 0.25
val_scenes: 8              # as many as the test scenes (240 pairs): with 3, 8 of the 90 pairs had a floor-plan route
#                            blocked by furniture, too few to choose between recipes on
episodes_per_scene: {small: 15, medium: 18, large: 20}
test_pairs_per_scene: 30   # 240 evaluation pairs (the rendered episodes and more start/goal pairs)
layout:
  area: {small: [10.0, 19.0], medium: [25.0, 75.0], large: [85.0, 120.0]}
camera:
  resolution: 96
