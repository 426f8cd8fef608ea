# Naive-FloDiff: predicts its pose with f_p (loss weight 0.005) and conditions on it.
# Settings and the paper-sized override: see flodiff_base.yaml.
defaults:
  - flodiff_base
  - _self_
variant: naive
inputs:
  condition: absolute    # it conditions on its own predicted pose, in world coordinates
action_prior: none       # a prior is placed at the given pose, which naive does not have
