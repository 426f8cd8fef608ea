# Frames with floor-plan depth labels ray-cast from the true pose (flona.localization.LocalizerDataModule).
_target_: flona.localization.LocalizerDataModule
root: ${paths.data_dir}/${world.name}   # with no dataset here, train generates ${world} first
image_size: 96             # frames centre-cropped to a square and resized to image_size^2
batch_size: 32
num_workers: 2
columns: ${oc.select:model.num_columns,40}
fov: ${oc.select:world.camera.fov,45.0}  # degrees; only for scenes without scene.json (official data)
d_min: ${oc.select:model.d_min,0.1}     # labels clipped to the depth bins' range
d_max: ${oc.select:model.d_max,15.0}
train_split: train
val_split: val             # never test: checkpoints, early stopping, calibration and rollouts during training
#                            read validation scenes of their own (flona.data.splits)
val_scenes: auto           # data without a val split (the released data): train scenes held out for validation,
#                            a list of names or a count; auto: the val split, else a tenth of train (>= 1)
val_scenes_seed: 0         # draws a counted holdout (fixed apart from seed, so seed sweeps validate alike)
frame_stride: 1            # every n-th frame of each trajectory
max_train_frames: null     # a seeded subset (null = all)
frames_per_epoch: null     # a new seeded draw of this many training frames every epoch (null = all)
augment: false             # training frames: colour gains and mirroring (depth columns reversed with them)
depth_map: floor_plan      # labels cast on: floor_plan (the localizer) | traversability (furniture too: the
#                            obstacle sensor, +experiment=obstacle_depth)
close_views: 0             # training frames rendered per scene near an obstacle, facing it (generated data only):
#                            the views just before a bump, which the expert episodes rarely show
close_view_distance: [0.18, 1.0]  # metres from the nearest obstacle, drawn evenly (0.18: the robot radius)
max_val_frames: 512
seed: ${seed}
table_cache_dir: ${paths.data_dir}/ray_tables   # ray tables per scene (file names carry a map hash)
table_cell: 0.1            # metres
table_orientations: 72     # 5 deg, the rays' spacing (F3Loc: 36)
table_max_range: 10.0      # metres
table_interior_only: false # true: skip cells outside the outer walls (F3Loc keeps every free cell)
pin_memory: false
check: true                # pre-flight check of the splits before the run (cached; false skips it)
