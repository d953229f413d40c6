# Weights & Biases: offline (files under <run folder>/wandb, or $WANDB_DIR/wandb when set) unless you are
# logged in or WANDB_MODE=online.
wandb:
  _target_: mtlfd.training.loggers.wandb_logger
  save_dir: ${paths.output_dir}
  project: mtlfd
  name: null
  group: null
  tags: []
  log_model: false
