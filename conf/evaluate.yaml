# python -m flona.evaluate +experiment=<name> [ckpt_path=...] [overrides]
defaults:
  - paths: default
  - hydra: default
  - world: small          # generated at data.root first when no dataset is there
  - data: flona
  - model: loc_flodiff    # only its group is used (experiments override it); the checkpoint carries the model
  - logger: csv
  - pose: gt
  - rollout: paper
  - metrics: paper        # scoring: paper | authors (SPL's l, collision rule; flona.evaluation.metrics)
  - _self_

experiment: custom
task: policy              # policy | localizer | none
agent: flodiff            # flodiff | loc_astar | route
seed: 0
run_dir: null             # filled with the Hydra run dir
ckpt_path: null           # the FloDiff (or localizer) checkpoint to evaluate
generate:
  seed: 0
  workers: 2
evaluation:
  split: test
  max_episodes: null      # null: every test episode (10 per test scene)
  batch_size: 16          # episodes advanced in lockstep: one batched policy call per round
  workers: 0              # simulation worker processes (0: in this process)
  restart_context_after_turn: true   # the policy's frame history starts anew after a recovery turn (as off-path samples)
  bump_radius: 0.3        # > 0: the route cue avoids, within this many metres, where the robot bumped (0: off,
  #                         the paper's agent); route-cue agents only (FloDiff with the route cue, agent=route)
  bump_weight: 50.0       #   at 1 + this many times the cost per metre (still through where there is no other way)
  bump_accumulate: false  #   true: each bump adds bump_weight on top of what its cells cost already (earlier bumps,
  #                         sightings), so that bumping again and again into one place turns the route round it
  bump_veto: false        #   FloDiff: samples passing within bump_radius of a bump are dropped; with none left the
  #                         plan is the route cue, which goes round the bumps (the data holds no states pressed
  #                         against furniture, where the network's samples can lead back into it)
  look_first_view: null    # degrees (the camera's fov): a plan leading out of the view first turns the robot to
  #                         look (a few mm of motion), so that the next frame sees the way (route-cue agents; null: off)
  obstacles:              # sightings: the route cue avoids what the camera saw (route-cue agents only)
    sensor: none          # none | oracle (rays on the traversability map: the perfect sensor, a reference) |
    #                       depth_camera (a perfect depth camera: what the camera's view holds, a reference) |
    #                       network (a trained obstacle-depth network: +experiment=obstacle_depth) |
    #                       policy (the obstacle head of the FloDiff checkpoint ckpt_path, model.heads.obstacle_columns)
    checkpoint: null      # sensor=network: <obstacle_depth run>/checkpoints/last.ckpt, or a list of them: an
    #                       ensemble (each column's bin distribution the mean of theirs)
    quantile: null        # sensor=network: each column's depth at this quantile of the network's bin distribution
    #                       (lower: more cautious); null: the distribution's mean
    columns: 40           # sensor=oracle / depth_camera: image columns with a distance each (a network: its own)
    fov: null             # sensor=oracle: degrees; null: the camera's (sightings count within model.inputs.seen_range)
    band: [0.15, 1.70]    # sensor=depth_camera: metres above the floor where what it sees is an obstacle
    #                       (the traversability maps' world.maps.obstacle_band)
    radius: null          # metres: route cells this close to a sighting cost more; null: model.inputs.seen_radius
    #                       (a policy's from its checkpoint: the rule it trained with when data seen_every > 0)
    plan_margin: null     # metres: a column's reading is a sighting only this much nearer than the floor plan's
    #                       wall along it (null: model.inputs.plan_margin, 0.3; larger: fewer false sightings on walls)
    frames_between: 0     # the sensor also reads this many frames of the waypoints passed since the last plan
    min_views: 1          # a route cell costs more once the sightings of this many frames covered it ...
    pass_weight: 0.0      #   less this many times the frames whose rays passed through it (the free space before
    #                       what each column saw: an occupancy grid's negative evidence; 0: sightings only)
  num_samples: 2          # diffusion samples averaged per plan (the authors' code: 30; CPU-sized default: on the
  #                         same 240 pairs 2 gave the SR of 8, 91.7 % [87.5, 94.5], with GT pose and 88.3 [83.7, 91.8]
  #                         vs 86.2 [81.3, 90.0] % at 0.3 m of pose noise, in 0.68 of the time; evaluation_time.py)
  sample_choice: mean     # mean: the samples averaged | clear (needs obstacles.sensor): the mean of those with the
  #                         fewest waypoints past the free space the current frame shows (a robot radius short)
  policy_batch_size: 16   # the policy always runs on exactly this many observations (padded): its float
  #                         arithmetic, and so every trajectory, then does not depend on batch_size, on the
  #                         episodes sharing a round or on a resumption; keep it a multiple of 8 (the CPU
  #                         kernels give the last rows of other sizes different bits)
  sampler: null           # ddpm | ddim, the reverse process; null: the checkpoint's (model.diffusion.inference)
  diffusion_steps: null   # denoising steps per plan, 1..model.diffusion.num_train_timesteps; null: the checkpoint's
  #                         (model.diffusion.num_inference_steps); k steps cost k/10 of the U-Net work of 10, and
  #                         accuracy (benchmarks/replan_latency.py --accuracy): measure the success rate first
  #                         0: no denoising, each plan is the residual head's mean (model.heads.residual)
  device: cpu             # cuda for the policy on a GPU
  threads: null           # torch's intra-op CPU threads (null: its default, one per core); the policy's last float
  #                         bits, so the paths, depend on it (the documented evaluations ran with 1)
  plots: 6                # the first k episodes drawn over their floor plans
  resume: true            # keep episodes already written in run_dir
  progress: true
  loc_astar:              # the Loc-A* planner (on the floor plan, dilated by the robot radius)
    robot_radius: 0.18
    cell: 0.05
    bump_radius: 0.0      # > 0: with bump memory (a disc this many metres round each bump leaves its floor plan;
    #                       0: the paper's Loc-A*)
localization:            # +experiment=f3loc: the localizer's offline evaluation
  split: test
  frames_per_scene: 64    # single-frame recall
  sequence_length: 100    # histogram-filter steps per sequence
  num_sequences: 32
  sequence_stride: 2      # frames between filter steps
  fuse_frames: 6          # fused recall: each test frame matched with up to 5 earlier frames of its trajectory
  fuse_spacing: 12        #   this many frames apart (0.54 m), at their odometry (1 frame: off); chosen on val
  motion_std: [0.1, 0.1]  # metres, radians: the filter's motion noise per step (F3Loc's)
  temperature: null       # likelihood exp(-L1 / temperature); null: the checkpoint's (F3Loc: 40)
  batch_size: 32
  device: null            # null: evaluation.device
