# The authors' code's scoring: SPL on the expert trajectory's length, failure once collisions reach tau_c.
defaults:
  - paper
  - _self_
spl_length: expert
collision_rule: authors
