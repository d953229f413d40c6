# @package _global_
# The paper's Figure 3 on this 2-core CPU (issue 9), about 2 h sequentially:
#   python train.py -m experiment=figure3_cpu
#   mtlfd-report multirun=<the multirun folder>       # paired differences, convergence, chance lines
# = fusion {attention, concat, spatial_attention} x aux {full, none} x seed {0, 1, 2}: 18 jobs. The
# paper's three variants are attention/full (MT-LfD), concat/full (no attention), attention/none (no
# aux); spatial_attention/full competes with attention; concat/none ("neither") and
# spatial_attention/none come free with the cartesian sweep and give each fusion its no-aux pair.
# To drop a fusion: hydra.sweeper.params.fusion=attention,concat (12 jobs).
# Parameter counts per variant (feature_dim 256, this camera): docs/training.md.
defaults:
  - override /encoder: small_cnn
  - override /trainer: cpu
hydra:
  sweeper:
    params:
      fusion: attention,concat,spatial_attention
      aux: full,none
      seed: 0,1,2
sim:
  sensors:
    rgb: {type: front_camera, width: 128, height: 72, fov_deg: 100.0}  # small_cnn map: 3 x 4 cells
data:
  path: ${paths.data_dir}/demos_figure3_128x72  # generated on first use (default town), shared by all jobs
  batch_size: 16
  generate:
    frames: 12000     # ~4x the quickstart set, so validation MSE is still falling at max_steps
    episodes: null
    max_frames: 600   # 100 s per episode at 6 fps: many short episodes = more varied starts
trainer:
  max_steps: 1500     # ~0.2 s/step at batch 16 on an idle core: ~5-6 min per job with validation
  val_check_interval: 100
  log_every_n_steps: 10
  enable_progress_bar: false
model:
  feature_dim: 256
