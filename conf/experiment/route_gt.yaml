# @package _global_
# Reference: the route cue driven as it is (no network), ground-truth pose. It is a route-prior policy
# with a zero residual (same route, same bump memory), so Loc-FloDiff(GT) against it shows what the
# learned part adds; against Loc-A*(GT) it shows what clearance and bump memory add.
defaults:
  - override /pose: gt
experiment: route_gt
task: none
agent: route
