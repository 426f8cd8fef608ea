# The paper's scale: 117 scenes (67 train / 50 test), 10 validation scenes, 150 / 180 / 200 episodes, 512 px frames.
defaults:
  - base
  - _self_
name: paper
scenes: {small: 30, medium: 60, large: 27}
test_fraction: 0.4274   # 50 of 117 scenes
val_scenes: 10          # beyond the paper's 117 scenes (its data has none): validation needs scenes of its own
episodes_per_scene: {small: 150, medium: 180, large: 200}
camera:
  resolution: 512
