# @package _global_
# One training and one validation batch, nothing written: python train.py debug=fdr
trainer:
  fast_dev_run: true
  accelerator: cpu
  devices: 1
