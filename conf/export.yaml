# Export a trained checkpoint as a deployable policy (docs/deploy.md).
#   mtlfd-export checkpoint=outputs/train/runs/<time>/checkpoints/best.ckpt               # ONNX
#   mtlfd-export checkpoint=... format=torchscript out_dir=deploy/town_policy
#   mtlfd-evaluate export=<checkpoint folder>/export/best_onnx                          # drive it
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: export
checkpoint: null  # a Lightning checkpoint written by training (required)
format: onnx  # onnx (runs on onnxruntime) | torchscript (torch.jit)
out_dir: null  # default: <checkpoint folder>/export/<checkpoint name>_<format>
