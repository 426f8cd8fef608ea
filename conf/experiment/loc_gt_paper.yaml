# @package _global_
# Loc-FloDiff(GT) with the paper's recipe: world-coordinate condition, goals at least H_p ahead, expert
# episodes only, the chunk denoised itself, the authors' fixed action range, constant lr 1e-4, no EMA, DDPM in 10
# steps. Compare with loc_gt.
defaults:
  - override /model: loc_flodiff
  - override /pose: gt
experiment: loc_gt_paper
task: policy
agent: flodiff
model:
  action_prior: none
  inputs:
    condition: absolute
  normalizer:
    fit: false
  optimizer:
    lr: 1.0e-4
  lr_scheduler:
    name: constant
  ema:
    enabled: false
  diffusion:
    inference: ddpm
    num_inference_steps: 10
data:
  goal_min_offset: null
  recovery_episodes: false
