# @package _global_
# The CPU recipe (docs/dagger.md): demonstrations, behaviour cloning and five DAgger iterations in the
# default town with the small CNN on a 128x72 camera, sized for <= 60 min on a 2-core CPU.
#   mtlfd-dagger dagger=drive_cpu
# Then score it on both suites with seeds it never saw (docs/benchmark.md, the current scores):
#   mtlfd-evaluate suite=town checkpoint=<run>/policy.ckpt 'suite.seeds=[10,11,12]'
defaults:
  - override /sim: default
  - override /data: default
  - override /suite: town
  - override /encoder: small_cnn
sim:
  sensors:
    rgb: {width: 128, height: 72}  # the small CNN trains ~6x faster than on 320x180 frames
data:
  path: ${paths.data_dir}/demos_drive_cpu
  batch_size: 16
  val_fraction: 0.08
  # no oversampling: start/turn/halt weights drove worse here (experiments/drive_cpu_recipe)
  generate:
    frames: 18000   # ~30 default-town episodes, ~3 min with 2 workers
    max_frames: 600  # 100 s per episode: starts, junctions and traffic rather than long cruises
    workers: 2
model:
  feature_dim: 256
trainer:
  val_check_interval: 400
  # validation only monitors here (an iteration ships by dagger.select or its last checkpoint,
  # dagger.drive: last), so it reads the first 24 of the recipe's 90 held-out batches (384
  # windows, ~1 min of driving): the whole set cost ~8 ms per training step on 2 cores. A count, since
  # a fraction of a small set can round to 0 batches. It runs under torch.inference_mode (Lightning's
  # default trainer.inference_mode)
  limit_val_batches: 24
# scored in the loop on a small slice of the town suite (6 episodes, seeds apart from the selection
# suites'); the full evaluation comes after
suite:
  seeds: [1]
  episodes: 1
  cells:
    - [straight, empty]
    - [one_turn, empty]
    - [navigation_dynamic, paper]  # the traffic cell: 120 vehicles / 140 pedestrians (v1's `regular`)
dagger:
  # the expert's share of the executed controls per iteration: BC, then five DAgger iterations
  beta: [1.0, 0.5, 0.25, 0.0, 0.0, 0.0]
  # training steps per iteration, and rollouts per iteration; 16 x 1800 beat 12 x 1200, 32 x 1800
  # and steps scaled with the aggregate (experiments/drive_cpu_recipe, experiments/traffic_cell)
  steps: [3000, 1800, 1800, 1800, 1800, 1800]
  episodes: 16
  max_frames: 600
  workers: 2
  evaluate: false  # only the shipped iteration is scored on the suite (time budget)
  # ship the iteration that drives best on a slice of both suites (seeds apart from the in-loop suite's
  # and the final evaluation's), not the last one; 4 x 18 episodes. Why: one iteration can undo the
  # last one's gains (experiments/seed_spread)
  select:
    first: 2
    suites:
      tiny: [suite=tiny, "suite.seeds=[0,1]"]
      town: [suite=town, "suite.seeds=[0]", suite.episodes=1,
             "suite.cells=[[straight,empty],[one_turn,empty],[navigation_dynamic,paper]]"]
