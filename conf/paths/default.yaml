# Relative paths are relative to the folder you launch from (Hydra does not chdir).
root_dir: .
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/outputs
output_dir: ${hydra:runtime.output_dir}  # this run's folder (one per job in a multirun)
