# Three scenes and a validation scene, a handful of short episodes, 64 px frames: for tests and quick looks (< 2 minutes).
defaults:
  - base
  - _self_
name: tiny
scenes: {small: 2, medium: 1, large: 0}
test_fraction: 0.34    # one of the three scenes
val_scenes: 1          # one validation scene
episodes_per_scene: {small: 4, medium: 5, large: 5}
test_pairs_per_scene: 6   # more than the 5 rendered episodes: pairs without frames too
episodes:
  recovery_per_episode: 1
  route_recovery_per_episode: 1
layout:
  area: {small: [12.0, 18.0], medium: [25.0, 35.0], large: [85.0, 100.0]}
camera:
  resolution: 64
