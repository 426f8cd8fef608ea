# A wiring check on a micro world (2 scenes, 32 px frames), models of a few thousand weights trained for a
# few batches, 2 episodes a method: about a minute on one core. The numbers mean nothing.
defaults:
  - quick
  - _self_
name: smoke
world: tiny
world_overrides: ["world.scenes={small: 1, medium: 1, large: 0}",
                  "world.episodes_per_scene={small: 2, medium: 3, large: 3}", world.camera.resolution=32]
data_root: ${paths.data_dir}/study_smoke
high_camera:
  height: 1.7
  data_root: ${paths.data_dir}/study_smoke_h170
launcher: basic
launcher_overrides: []
logger: csv
generate_overrides: [workers=1, progress=false]
train:
  policy: [model.encoder.name=test_efficientnet, model.d_model=64, model.fusion.num_layers=1,
           model.fusion.num_heads=2, "model.unet.down_dims=[16,32]", model.unet.step_embed_dim=32,
           data.image_size=32, data.horizon=8, data.batch_size=4, data.num_workers=0, data.val_samples=8,
           data.segments_per_episode=2, trainer.max_epochs=1, +trainer.limit_train_batches=2,
           callbacks.progress=null, trainer.enable_model_summary=false]
  loc_gt: []
  naive: []
  loc_diff: []
  localizer: [model.backbone=test_resnet, model.num_bins=16, model.embed_dim=32, model.num_heads=4,
              model.val_localize_frames=8, data.image_size=32, data.batch_size=4, data.num_workers=0,
              data.frames_per_epoch=8, data.max_val_frames=8, trainer.max_epochs=1, trainer.check_val_every_n_epoch=1,
              callbacks.progress=null,
              trainer.enable_model_summary=false]
evaluate:
  episodes: 2
  plots: 2
  navigation: [evaluation.num_samples=2, rollout.max_replans=5, evaluation.policy_batch_size=8]
  localizer: [data.image_size=32, localization.frames_per_scene=4, localization.num_sequences=2,
              localization.sequence_length=5]
