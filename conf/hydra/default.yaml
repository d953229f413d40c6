# One folder per run: outputs/train/runs/<time>; a multirun: outputs/train/multiruns/<time>/<job number>
# (each job's .hydra/overrides.yaml says which variant it is).
run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
