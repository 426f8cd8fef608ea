# @package _global_
# Loc-Diff with a route cue planned on what the camera saw alone: the floor plan stays masked (its token and
# its walls), and the cue goes from the pose to the goal over a map that is free wherever nothing was seen.
# Training: the sightings a perfect sensor makes from every 16th past frame of the episode (the rollout's
# re-plans). Rollouts: the obstacle sensor's (evaluation.obstacles.sensor=network
# evaluation.obstacles.checkpoint=<obstacle_depth run>/checkpoints/last.ckpt); without one the cue is the
# straight line to the goal. On the 90 deg world's validation scenes the sensor's rule that worked best for
# this cue was evaluation.obstacles.quantile=0.75 radius=0.4 look_first_view=90 (docs/evaluation.md).
defaults:
  - override /model: loc_diff
  - override /pose: gt
experiment: loc_diff_seen_gt
task: policy
agent: flodiff
model:
  action_prior: route      # the residual to the seen-map route cue
  inputs:
    route_map: seen
    seen_every: 16
