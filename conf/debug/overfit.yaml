# @package _global_
# Overfit 4 batches (losses should fall towards 0): python train.py debug=overfit encoder=small_cnn
trainer:
  overfit_batches: 4
  max_steps: 200
  val_check_interval: 50
  accelerator: cpu
