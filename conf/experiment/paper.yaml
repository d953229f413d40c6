# @package _global_
# The paper's settings (sec. 3.3, 5): python train.py experiment=paper
# ResNet-50 over 6 stacked 320x180 frames, soft-attention fusion, alpha=0.1 beta=0.2 gamma=1e-5,
# Adam lr 3e-4 with step decay. The paper gives no batch size or step count: 64 and 100k are ours.
defaults:
  - override /encoder: resnet50
  - override /fusion: attention
  - override /aux: full
  - override /trainer: gpu
data:
  batch_size: 64
  history: 6
scheduler:  # conf/scheduler/step.yaml
  step_size: 25000
trainer:
  max_steps: 100000
  val_check_interval: 2000
model:
  channels_last: true
  labels: paper  # Table 1's 13 affordances
  aux_speed_input: false  # the paper's heads read the observation feature only
