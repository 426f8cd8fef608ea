# Run multirun jobs in parallel processes on this machine: python -m flona.train -m hydra/launcher=local_parallel ...
defaults:
  - joblib
n_jobs: 2
