# <run folder>/metrics.csv, one row per log step; survives kill + resume (ResumableCSVLogger).
csv:
  _target_: mtlfd.training.loggers.ResumableCSVLogger
  save_dir: ${paths.output_dir}
  name: ""
  version: ""
