# SLURM through submitit (docs/training.md): one job per sweep point.
#   python train.py -m hydra/launcher=slurm hydra.launcher.partition=gpu fusion=attention,concat aux=full,none seed=0,1,2
defaults:
  - submitit_slurm
  - _self_
partition: null
timeout_min: 720
nodes: 1
tasks_per_node: 1  # with trainer=ddp across GPUs: = trainer.devices
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
array_parallelism: 12
