best_checkpoint:  # <run folder>/checkpoints/best.ckpt: lowest val/control_mse so far
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: val/control_mse
  mode: min
  save_top_k: 1
  auto_insert_metric_name: false
  enable_version_counter: false
last_checkpoint:  # <run folder>/checkpoints/last.ckpt at every validation: what ckpt_path=last resumes
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
resumable_metrics:  # keeps metrics.csv exact across kill + resume
  _target_: mtlfd.training.callbacks.ResumableMetrics
stop_on_non_finite:  # first NaN/inf loss or gradient: stop, naming the batch's episodes and frames
  _target_: mtlfd.training.callbacks.StopOnNonFinite
run_time_estimate:  # a few steps in: measured s/step and how long the whole run takes here
  _target_: mtlfd.training.callbacks.RunTimeEstimate
  warmup: 1
  steps: 3
  cpu_warn_hours: 1.0  # on a CPU, longer runs also get the CPU-sized recipe
