# Demonstration data (docs/dataset.md): where it lives, how windows are served, and how it is made
# when `path` is missing (train.py calls mtlfd.data.generate.ensure_dataset, then builds DemoDataModule).
path: ${paths.data_dir}/demos
history: 6           # frames per window: 5 history + current (the paper's stack)
history_dropout: 0.0  # training windows whose past frames all become the current one (copycat check)
batch_size: 32
val_fraction: 0.07   # held-out contiguous tail; the paper held out 10k of 150k frames
num_workers: 0       # frames sit decoded in memory: worker processes only add copies
seed: ${seed}
memory_budget_gb: 8.0  # decode all frames into RAM if they fit (320x180 RGB = 173 kB/frame), else read zarr
pin_memory: false
# null = validate on the held-out tail of `path`; a dataset folder = validate on all of it and train on
# all of `path` (DAgger validates every iteration on the same demonstrations this way)
val_path: null
# Oversampling of rare events against behaviour cloning's imbalance (mtlfd.data.sampling): a window is
# drawn with probability ~ the largest weight among its events, e.g. {start: 4.0, turn: 2.0, halt: 2.0}
sampling: null
# Applied batched on the device, training only; same parameters for all frames of a window.
# null disables one; ranges are [low, high]; intensities on the [0, 1] scale.
augment:
  gaussian_blur: {p: 0.2, sigma: [0.3, 1.5], kernel: 5}   # pixels
  gaussian_noise: {p: 0.2, std: [0.0, 0.04]}
  pixel_dropout: {p: 0.1, rate: [0.0, 0.03]}
  grayscale: {p: 0.1}
  contrast: {p: 0.3, factor: [0.7, 1.3]}
  intensity_shift: {p: 0.3, shift: [-0.08, 0.08], per_channel: true}
generate:
  frames: 150000     # the paper's size (~7 h at 6 fps); stops at this or `episodes`, whichever first
  episodes: null
  max_frames: 2400   # per episode (~6.7 min at 6 fps); the simulator may end it earlier (crash, goal)
  base_seed: 0       # episode i is driven with seed base_seed + i
  workers: 1         # simulator processes on this machine
  shard: 0           # this machine's shard of the seeds (i % num_shards == shard)
  num_shards: 1
  annotators: {primitives: {}}  # ANNOTATORS entries run on every finished episode
