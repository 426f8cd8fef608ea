# python -m flona.generate world=<tiny|small|paper> out_dir=<dir> seed=<n> workers=<n>
# Several jobs: python -m flona.generate -m world=paper out_dir=<dir> shards=8 shard=0,1,2,3,4,5,6,7 hydra/launcher=cluster_cpu
defaults:
  - paths: default
  - hydra: default
  - world: small
  - _self_

out_dir: ${paths.data_dir}/${world.name}   # dataset root (the official FloNa layout)
seed: 0
workers: 2            # scenes generated in parallel processes (per job)
overwrite: false      # replace a world made with other parameters in out_dir
progress: true
shards: 1             # jobs that build the world together; each builds every shards-th scene ...
shard: 0              # ... from this one (0 .. shards-1); the last job to end writes the world-level files
