# A short overlay clip of the validation sequence at every validation (docs/benchmark.md):
# camera + predicted vs true affordances, primitives, controls and both attention stages.
#   python train.py 'callbacks=[default,attention_clip]'
# Clips land in <run folder>/attention_clips/ and, with logger=wandb, in wandb as val/attention_clip.
attention_clip:
  _target_: mtlfd.training.callbacks.AttentionClipCallback
  frames: 24  # the first 24 validation windows = 4 s at the paper's 6 Hz
  every_n_epochs: 1
  fps: 6.0
  dirpath: null  # default: <run folder>/attention_clips
  suffix: .gif  # or .mp4
