# @package _global_
# The paper's Figure 3 on this 2-core CPU (issue 9), in the tiny town, where a 1200-step small-CNN
# policy succeeds in some closed-loop episodes and fails in others, so closed-loop success can tell
# the variants apart (in the default town, BC alone turns at almost no junction):
#   python scripts/figure3.py --out outputs/figure3     # train + closed-loop score every job, report
# or the training grid alone:
#   python train.py -m experiment=figure3_cpu
#   mtlfd-report multirun=<the multirun folder>       # paired differences, convergence, chance lines
# = fusion {attention, concat, spatial_attention} x aux {full, none} x seed {0, 1, 2}: 18 jobs. The
# paper's three variants are attention/full (MT-LfD), concat/full (no attention), attention/none (no
# aux); spatial_attention/full competes with attention; concat/none ("neither") and
# spatial_attention/none come free with the cartesian sweep and give each fusion its no-aux pair.
# To drop a fusion: hydra.sweeper.params.fusion=attention,concat (12 jobs).
# Parameter counts per variant (feature_dim 256, this camera): docs/training.md.
defaults:
  - override /sim: tiny
  - override /data: tiny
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
  path: ${paths.data_dir}/demos_figure3_tiny  # generated on first use (tiny town), shared by all jobs
  batch_size: 16
  generate:
    frames: 8000      # ~3x the quickstart set, so validation MSE is still falling at max_steps
    episodes: null
    max_frames: 300   # 50 s per episode at 6 fps: many short episodes = many starts and junctions
trainer:
  max_steps: 1200     # ~0.2 s/step at batch 16 on an idle core: ~5 min per job with validation
  val_check_interval: 100
  log_every_n_steps: 10
  enable_progress_bar: false
model:
  feature_dim: 256
