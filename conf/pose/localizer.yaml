# The F3Loc-style localizer's pose from the rendered frames (flona.evaluation.localizer_pose.LocalizerPose).
name: localizer
checkpoint: null            # required: <f3loc run dir>/checkpoints/last.ckpt (python -m flona.train +experiment=f3loc)
mode: fused                 # fused: every frame matched with the frames of the last fuse_frames - 1 estimates at
#                             their odometry (chosen on the validation scenes: Loc-A*(F3) 79.6 % against the filter's
#                             55.8) | filter: a histogram filter over the episode (F3Loc's) | single: every frame alone
init: uniform               # filter start: uniform over the floor plan | start: a Gaussian around the start pose
init_std: [0.5, 0.5]        # metres, radians: spread of init=start
motion_std: [0.1, 0.1]      # metres, radians: the filter's motion noise (F3Loc's)
odometry_noise: [0.0, 0.0]  # metres (on dx and dy), radians: Gaussian noise on the true odometry
image_size: null            # network input side; null = the checkpoint's training image size
fov: null                   # degrees; null = the scene's camera fov (scene.json), else the checkpoint's
temperature: null           # likelihood exp(-L1 / temperature), L1 in metres; null = the checkpoint's (F3Loc: 40)
fuse_frames: 6              # fused mode: frames matched together (at their odometry), the current one included
frames_between: 0           # filter mode: the filter also steps through this many frames of the waypoints passed
#                             since the last estimate (rendered for it), each at its odometry (0: the current frame only)
root: ${data.root}          # the dataset whose floor plans the episodes' scenes use
table_cache_dir: ${paths.data_dir}/ray_tables   # ray tables per scene (file names carry a map hash)
device: cpu
seed: ${seed}               # the run's seed: odometry noise per episode drawn from (seed, episode)
