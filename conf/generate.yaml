# python -m flona.generate world=<tiny|small|paper> out_dir=<dir> seed=<n> workers=<n>
defaults:
  - paths: default
  - hydra: default
  - world: small
  - _self_

out_dir: ${paths.data_dir}/${world.name}   # dataset root (the official FloNa layout)
seed: 0
workers: 2            # scenes generated in parallel processes
overwrite: false      # replace a world made with other parameters in out_dir
progress: true
