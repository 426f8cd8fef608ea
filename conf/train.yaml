# python -m flona.train +experiment=<name> [overrides]
defaults:
  - paths: default
  - hydra: default
  - world: small          # generated at data.root first when no dataset is there
  - data: flona
  - model: loc_flodiff
  - trainer: cpu
  - logger: default
  - callbacks: default
  - pose: gt              # pose source of rollouts (evaluation and the rollout callback)
  - rollout: paper        # rollout protocol: paper | official
  - metrics: paper        # scoring of rollouts: paper | authors
  - _self_

experiment: custom        # set by +experiment=<name>
task: policy              # policy | localizer | none (methods with nothing to train)
agent: flodiff            # who drives in rollouts: flodiff | loc_astar
seed: 0
run_dir: null             # filled with the Hydra run dir; set it when calling flona.train.train yourself
ckpt_path: null           # resume from this checkpoint; last: the run dir's checkpoints/last.ckpt once there is one
monitor: val/ade          # the best checkpoint minimises this
generate:                 # how the world is built when data.root holds none
  seed: 0
  workers: 2
