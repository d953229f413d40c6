# Generate expert demonstrations (docs/dataset.md). Resumable: rerun the same command after a crash.
#   mtlfd-generate                                   # data/default + sim/default into data.path
#   mtlfd-generate data=tiny sim=tiny episodes=20    # a small dataset
#   mtlfd-generate workers=2 frames=20000 path=data/big
#   mtlfd-generate -m shard=0,1 num_shards=2 hydra/launcher=joblib   # two shards into one folder
defaults:
  - _self_
  - data: default
  - sim: default
  - paths: default
  - hydra: default
  - optional local: default

task_name: generate
seed: 0
progress: true
# Short names for the data.generate settings (override either spelling).
path: ${data.path}
frames: ${data.generate.frames}
episodes: ${data.generate.episodes}
max_frames: ${data.generate.max_frames}
base_seed: ${data.generate.base_seed}
workers: ${data.generate.workers}
shard: ${data.generate.shard}
num_shards: ${data.generate.num_shards}
annotators: ${data.generate.annotators}
