# @package _global_
# The CPU recipe (docs/dagger.md): demonstrations, behaviour cloning and five DAgger iterations in the
# default town with the small CNN on a 128x72 camera, sized for <= 60 min on a 2-core CPU.
#   mtlfd-dagger dagger=drive_cpu
# Then score it on both suites with seeds it never saw (docs/benchmark.md):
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
  # no oversampling: data.sampling={start: 4, turn: 2, halt: 2} measured worse here (town slice 5/18
  # against 12/18 without it, tiny suite 15/30 against 21/30; docs/benchmark.md)
  generate:
    frames: 18000   # ~30 default-town episodes, ~3 min with 2 workers
    max_frames: 600  # 100 s per episode: starts, junctions and traffic rather than long cruises
    workers: 2
model:
  feature_dim: 256
trainer:
  val_check_interval: 400
# scored in the loop on a small slice of the town suite (6 episodes, seeds apart from the selection
# suites'); the full evaluation comes after
suite:
  seeds: [1]
  episodes: 1
  cells:
    - [straight, empty]
    - [one_turn, empty]
    - [navigation_dynamic, regular]
dagger:
  # three iterations left it at 0.5 x the expert's success on the town slice; two more of beta 0 follow
  beta: [1.0, 0.5, 0.25, 0.0, 0.0, 0.0]
  # 16 rollouts and 1800 steps per iteration (was 12 and 1200: tiny suite 21/30 -> 28/30, town slice
  # 12/18 -> 14/18 on unseen seeds at training seed 0; seeds 1, 2, 3: 24, 17, 29 of 30 and 12, 8, 13 of
  # 18 (docs/benchmark.md: it drives in 3 of 4 training seeds); 35-43 min wall run alone on
  # 2 cores; docs/benchmark.md)
  steps: [3000, 1800, 1800, 1800, 1800, 1800]
  episodes: 16
  max_frames: 600
  workers: 2
  evaluate: false  # only the shipped iteration is scored on the suite (time budget)
  # ship the iteration that drives best on a slice of both suites, not the last one: one iteration can
  # move the tiny suite from 28/30 to 18/30 (docs/benchmark.md, "Why the training seeds spread");
  # iterations 2-5 x 18 episodes, 1-2 min each. Seeds apart from the in-loop suite's and the final evaluation's.
  select:
    first: 2
    suites:
      tiny: [suite=tiny, "suite.seeds=[0,1]"]
      town: [suite=town, "suite.seeds=[0]", suite.episodes=1,
             "suite.cells=[[straight,empty],[one_turn,empty],[navigation_dynamic,regular]]"]
