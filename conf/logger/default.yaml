# CSV and TensorBoard; add wandb with logger=all (or logger=wandb alone).
defaults:
  - csv
  - tensorboard
