# Loc-FloDiff: conditioned on the given pose (ground truth, noisy or the localizer's).
# Settings and the paper-sized override: see flodiff_base.yaml.
defaults:
  - flodiff_base
  - _self_
variant: loc
