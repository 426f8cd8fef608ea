# The rollout of the authors' released code (FACTS 2), where it differs from the paper.
defaults:
  - paper
  - _self_
executed_steps: 20
turn_direction: random          # one direction drawn per collision
max_path_length: null
max_replans: 90
max_stalled_plans: null
collision_check: traversability # the sub-step lands on an obstacle pixel of the traversability map
