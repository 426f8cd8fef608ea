# The default world seen by the authors' code's camera: 90 deg instead of the paper's 45, so that furniture stays
# in view down to about 0.3 m (worlds.md, "What the camera sees"). The same scenes, episodes and test pairs.
defaults:
  - small
  - _self_
name: small_fov90
camera:
  fov: 90.0
