# @package _global_
# The paper's ablation (Fig. 3) on a CPU: python train.py -m experiment=ablation
# = fusion {attention, concat} x aux {full, none} x seed {0, 1, 2}: 12 jobs, one folder each.
defaults:
  - override /encoder: small_cnn
  - override /trainer: cpu
hydra:
  sweeper:
    params:
      fusion: attention,concat
      aux: full,none
      seed: 0,1,2
trainer:
  max_steps: 300
  val_check_interval: 50
model:
  feature_dim: 256
