# How episodes are scored (flona.evaluation.metrics.MetricsConfig): the paper's definitions.
tau_d: [0.25, 0.30, 0.35]      # metres: success once the goal is closer than this
tau_c: [0, 1, 10, 30, 50, inf] # collision budgets
spl_length: geodesic           # SPL's l: geodesic (shortest path on the traversability map dilated by the robot
#                                radius; the paper, Anderson et al. 2018) | expert (the expert trajectory's length)
collision_rule: paper          # paper: fail once collisions exceed tau_c (success needs <= tau_c) | authors: once
#                                they reach tau_c
collision_unit: state          # one collision = state: every collided sub-step and every recovery turn still
#                                blocked (the authors' code) | contact: one contact event (a run of collided states)
collisions_tau_d: 0.30         # goal radius of the mean collisions (the paper's Table 2)
bootstrap_samples: 2000        # scene-level bootstrap resamples for the clustered intervals (0: none)
bootstrap_seed: 0
