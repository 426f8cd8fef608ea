# python -m flona.study study=<smoke|quick|paper> [study.<key>=...]: train and evaluate what the paper's
# tables need (every training and evaluation a job of a Hydra multirun), then write report.md in the run dir.
defaults:
  - paths: default
  - hydra: default
  - study: quick
  - _self_

run_dir: null             # the report's folder; filled with the Hydra run dir (outputs/study/<time>)
hydra:
  job:
    name: study
