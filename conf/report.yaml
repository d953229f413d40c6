# The ablation report (the paper's Figure 3) of a training multirun (docs/benchmark.md).
#   mtlfd-report multirun=outputs/train/multiruns/<time>
#   mtlfd-report multirun=... out_dir=docs/figures/ablation wandb=true
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: report
multirun: null  # the folder `train.py -m` wrote (required)
out_dir: null  # default: <multirun>/report
wandb: false  # also log the plots and the table to wandb (offline unless logged in)
# CSV columns of the two curves; null = found automatically (val/control_mse, val/primitive_accuracy)
columns:
  control_mse: null
  primitive_acc: null
