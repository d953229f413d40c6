# @package _global_
# The CPU recipe (docs/dagger.md): demonstrations, behaviour cloning and DAgger in the default town,
# sized to finish in <= 60 min on a 2-core CPU.   mtlfd-dagger dagger=drive_cpu
defaults:
  - override /sim: default
  - override /data: default
  - override /suite: town
  - override /encoder: small_cnn
sim:
  sensors:
    rgb: {width: 128, height: 72}
data:
  path: ${paths.data_dir}/demos_drive_cpu
dagger:
  beta: [1.0, 0.5, 0.25, 0.0]
