# A few short episodes, for tests and `make quickstart` (use with sim=tiny). The camera is the sim
# config's (sim.sensors.rgb, 320x180 by default): set its width and height for a small one.
defaults:
  - default
  - _self_
path: ${paths.data_dir}/demos_tiny
batch_size: 16
val_fraction: 0.1
generate:
  frames: 3000
  episodes: 12
  max_frames: 300    # 50 s of driving at 6 fps
  workers: 1
