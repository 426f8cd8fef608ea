# The paper's scale (world=paper: 117 scenes, 500 test episodes, 512 px) on GPU machines, every job a SLURM
# job through submitit (hydra.launcher.partition=<p> in launcher_overrides). Not run here: it needs GPUs and
# about 1 TB of disk for the two worlds.
defaults:
  - quick
  - _self_
name: paper
world: paper
data_root: ${paths.data_dir}/paper
high_camera:
  height: 1.7
  data_root: ${paths.data_dir}/paper_h170
launcher: cluster
launcher_overrides: []
logger: all
generate_overrides: [workers=8]
train:
  policy: [trainer=gpu, model.encoder.name=efficientnet_b0, data.num_workers=8]
  loc_gt: [trainer.max_epochs=10]
  naive: [trainer.max_epochs=10]
  loc_diff: [trainer.max_epochs=10]
  localizer: [trainer=gpu, trainer.max_epochs=10, trainer.check_val_every_n_epoch=1, data.num_workers=8]
evaluate:
  episodes: null          # all 500
  plots: 6
  navigation: [evaluation.device=cuda, evaluation.workers=8, evaluation.num_samples=30]
  localizer: [localization.device=cuda]
