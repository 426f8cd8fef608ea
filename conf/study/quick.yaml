# The default world on this kind of machine (2 CPU cores), sized to end within 150 minutes. Measured on a fresh
# clone: 144 min (worlds 10.7, training 48.8, evaluation 84.3; the longest jobs: Loc-FloDiff driven by the 1.70 m
# localizer, 57 min, and Naive-FloDiff, 37 min, whose failing episodes run to the limits).
name: quick               # jobs live in ${paths.output_dir}/study/<name>/jobs: a later run of the same name reuses them
world: small              # world preset of every job
world_overrides: []       # world.<key>=... given to every job (and to the generator)
data_root: ${paths.data_dir}/small            # the 0.85 m world (generated there unless it exists)
high_camera:              # the camera-height study (Table A1): the same world seen from higher up
  height: 1.7             # metres
  data_root: ${paths.data_dir}/small_h170
seed: 0                   # of the worlds, trainings and evaluations
launcher: local_parallel  # hydra/launcher of every multirun: basic (one job after the other) | local_parallel
#                           (joblib, hydra.launcher.n_jobs at a time) | cluster (SLURM through submitit)
launcher_overrides: [hydra.launcher.n_jobs=2]   # e.g. [hydra.launcher.partition=gpu] for cluster
logger: all               # logger group of every job: csv | default (CSV + TensorBoard) | all (+ wandb offline)
generate_overrides: [workers=2, progress=false]   # 2 processes per world (one world 5.7 min; both at once ~11)
experiments:              # the experiment behind each role (loc_gt_paper: the paper's recipe)
  loc_gt: loc_gt
  naive: naive
  loc_diff: loc_diff_gt
train:                    # overrides of the trainings
  policy: []              # every FloDiff training (Loc-FloDiff, Naive, Loc-Diff)
  loc_gt: [trainer.max_epochs=6]
  naive: [trainer.max_epochs=4]
  loc_diff: [trainer.max_epochs=4]
  localizer: [trainer.max_epochs=3]   # both localizers (0.85 m and 1.70 m)
evaluate:
  episodes: 200           # test episodes per method (evaluation.max_episodes; null: all), spread over the test scenes
  plots: 4                # episodes drawn over their floor plans per method
  navigation: []          # overrides of every rollout evaluation (e.g. evaluation.workers=2)
  localizer: []           # overrides of the localizer evaluations (localization.*)
noise_levels: [0.1, 0.3, 0.5]   # metres of Gaussian pose noise (Table 3)
train_pose_noise: 0.3     # metres: Loc-FloDiff also trained on input poses this noisy (data.pose_noise_std) and
#                           evaluated at 0 and every noise level (Table 3's second column; null: not trained)
headline: {tau_d: "0.3", tau_c: "50"}   # the cell the orderings and the paper's numbers refer to
