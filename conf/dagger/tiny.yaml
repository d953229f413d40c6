# @package _global_
# mtlfd-dagger's default recipe: the tiny town, the small CNN on a 128x72 camera (what make quickstart runs).
#   mtlfd-dagger dagger=tiny        # (the default)
defaults:
  - override /data: tiny
  - override /encoder: small_cnn
sim:
  sensors:
    rgb: {width: 128, height: 72}  # the small CNN trains ~6x faster than on 320x180 frames
data:
  path: ${paths.data_dir}/demos_tiny_128x72
  val_fraction: 0.1
trainer:
  val_check_interval: 200
  # validation only monitors here (an iteration ships by dagger.select or its last checkpoint,
  # dagger.drive: last), so it reads the first 6 of the recipe's 19 held-out batches (96
  # windows, ~16 s of driving): the whole set cost ~3 ms per training step on 2 cores. A count, since
  # a fraction of a small set can round to 0 batches. It runs under torch.inference_mode (Lightning's
  # default trainer.inference_mode)
  limit_val_batches: 6
  enable_progress_bar: true
# the DAgger settings are conf/dagger.yaml's (this recipe keeps them all)
