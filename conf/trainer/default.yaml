_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
precision: 32-true  # bf16-mixed works on CPU and GPU
max_steps: 20000
max_epochs: -1
val_check_interval: 500  # optimizer steps between validations (and checkpoints), across epochs
check_val_every_n_epoch: null
limit_val_batches: 1.0
log_every_n_steps: 10
num_sanity_val_steps: 0
gradient_clip_val: null
deterministic: false
enable_progress_bar: true
plugins:  # checkpoints written to a temp file and renamed: a kill never leaves half a last.ckpt
  - _target_: mtlfd.training.checkpoint_io.AtomicCheckpointIO
