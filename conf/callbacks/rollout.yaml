# The default callbacks plus closed-loop rollouts every few epochs: callbacks=rollout
defaults:
  - default
rollout:
  _target_: flona.callbacks.RolloutEvaluation
  out_dir: ${run_dir}/rollouts
  every_n_epochs: 5
  max_episodes: 8          # a fixed subset of the validation episodes, spread over the val scenes
  num_samples: 4           # diffusion samples averaged per plan
  batch_size: 8
  policy_batch_size: 8     # the policy's fixed batch shape (see evaluation.policy_batch_size)
  bump_radius: 0.3         # bump memory (see evaluation.bump_radius; 0: off)
  bump_weight: 50.0
  protocol: ${rollout}
  pose: ${pose}
  metrics: ${metrics}
  plots: 4
  seed: ${seed}
