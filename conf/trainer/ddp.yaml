# Lightning DDP. As shipped: 2 CPU processes over gloo (what the slow test runs).
# On GPUs: trainer=ddp trainer.accelerator=gpu trainer.devices=4 trainer.strategy.process_group_backend=nccl
# Multi-node: add trainer.num_nodes=N and launch with SLURM (hydra/launcher=slurm) or torchrun.
defaults:
  - default
accelerator: cpu
devices: 2
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  process_group_backend: gloo
  find_unused_parameters: false
