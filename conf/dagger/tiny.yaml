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
  enable_progress_bar: true
# the DAgger settings are conf/dagger.yaml's (this recipe keeps them all)
