# Loc-Diff: Loc-FloDiff with the floor-plan token masked in training and inference.
# Settings and the paper-sized override: see flodiff_base.yaml.
defaults:
  - flodiff_base
  - _self_
variant: loc_diff
action_prior: goal       # the route cue comes from the floor plan, which Loc-Diff masks
