# Shared FloDiff settings (flona.policies.FloDiffPolicy); the variants below select `variant`.
# Light default for a 2-core CPU: mobilenetv3_small_100 encoders (10.7 M parameters in all); a training
# step of batch 32 takes ~0.4 s at 64 px and ~0.6 s at 96 px, so 600-1000 steps fit in about 20 minutes
# with data loading (benchmarks/training_throughput.py).
# Paper-sized model (EfficientNet-B0 for psi and phi at 96 px, 15.8 M parameters; ~2.2 s per step here):
#   model.encoder.name=efficientnet_b0 data.image_size=96
# Authors' code instead of the paper: model.floor_plan_input=rgb_and_plan model.loss_weights.diffusion=0.999
#   model.lr_scheduler.name=cosine (4 warm-up epochs); their "EMA" is a plain copy (leave ema disabled).
_target_: flona.policies.FloDiffPolicy
variant: loc
# The batch geometry follows the data config when there is one (checked on every batch):
context_size: ${oc.select:data.context_size,3}   # C past frames; C+1 observation tokens
horizon: ${oc.select:data.horizon,32}            # H_p, divisible by 4 (U-Net levels)
image_size: ${oc.select:data.image_size,64}      # S of obs_images and floor_plan
d_model: 256
floor_plan_input: plan   # plan (paper: floor plan alone) | rgb_and_plan (code: 6-channel [current RGB, plan])
pose_scale: 0.045        # pose/goal enter c_t as raw world coordinates in units of this many metres
encoder:
  name: mobilenetv3_small_100   # any timm model; paper: efficientnet_b0
  norm: group            # batch | group (GroupNorm, 8 groups, the authors' choice)
  groups: 8
  channels_last: true
  pretrained: false      # trained from scratch as in the paper
fusion:
  num_layers: 4
  num_heads: 4
  ff_mult: 4
  dropout: 0.1
  positional: sinusoidal # sinusoidal | learned
unet:
  down_dims: [64, 128, 256]
  kernel_size: 3
  groups: 8
  step_embed_dim: 256
  film_scale: false      # false: additive FiLM (authors' code); true: scale and bias
heads:
  distance_hidden: [64, 16]
  pose_hidden: [64, 16]
  detach_pose: false     # naive: true stops the diffusion gradient through the predicted pose
  obstacle_columns: 0    # > 0: an auxiliary head reads, from the current frame, the distance to the nearest
  obstacle_hidden: [256] #   obstacle along each of this many image columns (labels: rays on the traversability map,
  #                        capped at inputs.seen_range + plan_margin); psi learns what the floor plan leaves out
  obstacle_input: token  # token: an MLP (obstacle_hidden) on the frame's token | features: one attention query per
  obstacle_feature_index: -2  # column over psi's feature stage of this index (-2: stride 16), as the localizer reads
  residual: false        # true: a regression head predicts the mean of the chunk (normalised residual to the prior)
  residual_hidden: [256, 256]  # from c_t, trained on its squared error; the diffusion denoises what the expert adds
  residual_input: cond   # cond: the head reads c_t | features: the relative condition's raw features alone (goal
  #                        vector, route cue, inputs.plan_rays, model.depth_sensor's depths), as deviation_probe.py
normalizer:              # robot-frame waypoints / spacing -> per-step deltas -> [-1, 1] from [low, high]
  spacing: 0.045
  low: [-2.5, -4.0]      # the authors' range (used when fit is false)
  high: [5.0, 4.0]
  fit: true              # low/high from the training data's steps (paper recipe: false)
  fit_margin: 0.1
  fit_quantile: 0.01     # share of the steps left outside the fitted range on each side (0: min to max)
inputs:                  # how flona.data.inputs.PolicyInputs builds the inputs, in training and rollouts alike
  condition: relative    # relative: goal in the robot frame + floor-plan route | absolute: world coordinates (paper)
  route_points: 8        # route cue: A* on the floor plan (walls only) from the pose to the goal, the next
  route_spacing: 0.25    #   route_points points every route_spacing metres in the robot frame (0 points: none)
  route_radius: 0.18     # metres: the floor plan shrunk by the robot radius for the route
  route_clearance: 0.1   # metres beyond it kept from walls where there is room
  route_cell: 0.05       # metres
  look_ahead: 0.27       # metres: heading point ahead of the pose where the data has none (rollouts)
  route_map: floor_plan  # the route is planned on: floor_plan | seen (what the camera saw alone: Loc-Diff)
  seen_every: 0          # training: the route cue also goes round what a perfect sensor saw from every
  #                        seen_every-th past frame of the episode (16: the rollout's re-plans; 0: not)
  seen_columns: 40       # sightings (training: rays on the traversability map; rollouts: evaluation.obstacles)
  seen_range: 3.0        #   metres: a ray meeting something nearer is a sighting
  seen_radius: 0.25      #   route cells this close to a sighting cost 1 + seen_weight times more
  seen_weight: 50.0
  plan_margin: 0.3       #   on the floor plan, a sighting must be this much nearer than the plan's wall on its ray
  plan_rays: 0           # > 0: the distances to the floor plan's walls along this many rays evenly round the robot
  plan_ray_range: 2.0    #   (metres, capped here) join the relative condition (what the route cue leaves out: doors)
action_prior: route      # the chunk denoised is the residual to: route (the floor-plan route cue, steps of
#                          normalizer.spacing) | goal (the straight line to the goal) | none (the paper: the chunk)
diffusion:
  num_train_timesteps: 10
  beta_schedule: squaredcos_cap_v2
  clip_sample: true
  inference: ddpm        # ddpm | ddim (deterministic: a worse single sample here, val ADE 0.124 vs 0.097 m)
  num_inference_steps: 3 # of num_train_timesteps (t = 6, 3, 0); val ADE as with all 10 (paper: 10, loc_gt_paper)
loss_weights:
  diffusion: 1.0         # authors' code: 0.999
  distance: 0.001
  pose: 0.005            # naive only
  obstacle: 0.1          # the obstacle head's L1 (metres), with heads.obstacle_columns > 0
  deviation: 0.0         # a sample's diffusion loss weighs 1 + this x its expert's largest distance (metres) from
  #                        the prior (the route cue), so that the few samples that go round furniture count more
  residual: 1.0          # the residual head's squared error (normalised chunk), with heads.residual
optimizer:
  lr: 3.0e-4             # paper: 1e-4
  weight_decay: 0.01
  betas: [0.9, 0.999]
  fused: true            # fused AdamW kernel (CPU and CUDA)
lr_scheduler:
  name: cosine           # cosine with warm-up (authors' code) | constant (paper)
  warmup_epochs: 1       # cosine only (authors' code: 4)
  min_lr_ratio: 0.05
ema:
  enabled: true          # validate and predict with the EMA weights (NoMaD); paper recipe: false
  power: 0.75
  inv_gamma: 1.0
  max_decay: 0.9999
val_num_samples: 1       # diffusion samples averaged per validation chunk (the code averages 30 at inference)
val_seed: 0              # validation noise is seeded, so val numbers are deterministic
depth_sensor: null       # an obstacle_depth run's checkpoint: its column depths of the current frame (frozen) join
#                          the relative condition, in training and rollouts alike (null: none)
