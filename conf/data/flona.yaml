# FloNaDataModule: random episode segments with resampled goals (train scenes), a fixed seeded set (val scenes).
_target_: flona.data.datamodule.FloNaDataModule
root: ${paths.data_dir}/${world.name}   # with no dataset here, train/evaluate generate ${world} first
context_size: 3            # past frames besides the current one
horizon: 32                # H_p predicted positions
image_size: 96             # frames and floor plan resized to image_size^2
goal_min_offset: 1         # frames ahead of t (targets held at a closer goal: arrival is learned); paper: null = horizon
goal_max_offset: null      # null = up to the end of the episode
distance_unit: frames      # frames (the authors' label) | metres
recovery_episodes: true    # also draw from the world's off-path episodes (paper: false)
recovery_share: 0.4        # share of each epoch's samples drawn from them
recovery_start_prob: 0.5   # of those, the share at their turned, displaced first frame
obstacle_columns: ${oc.select:model.heads.obstacle_columns,0}   # samples carry the obstacle head's labels
pose_noise_std: 0.0        # metres of Gaussian noise on x and y of each training sample's input pose (labels stay
#                            the true motion): training for a noisy pose source (pose=noisy); validation is noise-free
inputs: ${oc.select:model.inputs,null}   # the policy's input settings (one builder for training and rollouts)
batch_size: 32
num_workers: 2
segments_per_episode: 8    # samples drawn from every training episode per epoch
val_samples: 256
train_split: train
val_split: val             # never test: checkpoints, early stopping, calibration and rollouts during training
#                            read validation scenes of their own (flona.data.splits)
val_scenes: auto           # data without a val split (the released data): train scenes held out for validation,
#                            a list of names or a count; auto: the val split, else a tenth of train (>= 1)
val_scenes_seed: 0         # draws a counted holdout (fixed apart from seed, so seed sweeps validate alike)
seed: ${seed}
check: true                # pre-flight check of the splits before the run (cached; false skips it)
