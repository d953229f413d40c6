# @package _global_
# One GPU, everything on: python train.py trainer=gpu (experiment=paper uses it).
# Each setting is measured by benchmarks/gpu_train.py (docs/speed.md) — switch one off to compare.
defaults:
  - default@trainer
trainer:
  accelerator: gpu
  precision: bf16-mixed  # autocast to bfloat16; weights and optimizer state stay fp32
model:
  channels_last: true  # NHWC convolutions (tensor-core friendly); the network converts its input
  compile: false  # true: torch.compile the network (minutes of compilation, then faster steps)
data:
  pin_memory: true  # page-locked host batches: Lightning copies them with non_blocking=True
  # augmentation already runs on the batch's device (DemoDataModule.on_after_batch_transfer)
