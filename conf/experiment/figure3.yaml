# @package _global_
# The paper's Figure 3 at the paper's sizes, for a GPU (issue 9): the same grid as figure3_cpu with
# ResNet-50 over 6 stacked 320x180 frames (layer4 map 6 x 10 cells for spatial_attention).
#   python train.py -m experiment=figure3
#   mtlfd-report multirun=<the multirun folder>
# = fusion {attention, concat, spatial_attention} x aux {full, none} x seed {0, 1, 2}: 18 jobs.
# The paper gives no batch size or step count: 64 and 20k are ours (grow max_steps if val control MSE
# is still falling; the report's convergence numbers say so).
defaults:
  - override /encoder: resnet50
  - override /trainer: gpu
hydra:
  sweeper:
    params:
      fusion: attention,concat,spatial_attention
      aux: full,none
      seed: 0,1,2
data:
  batch_size: 64
  num_workers: 4
trainer:
  max_steps: 20000
  val_check_interval: 1000
  enable_progress_bar: false
scheduler:  # conf/scheduler/step.yaml
  step_size: 10000
model:
  channels_last: true
