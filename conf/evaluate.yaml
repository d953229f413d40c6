# Closed-loop evaluation of a policy on a benchmark suite (docs/benchmark.md).
#   mtlfd-evaluate                                   # the expert on the tiny suite (the reference)
#   mtlfd-evaluate suite=town workers=2              # the full benchmark, training + held-out town
#   mtlfd-evaluate checkpoint=outputs/train/runs/<time>/checkpoints/best.ckpt video=true
# A suite picks its own sim config (the tiny suite drives the tiny town); `sim.*` overrides still apply.
defaults:
  - _self_
  - sim: default
  - suite: tiny
  - paths: default
  - hydra: default

task_name: evaluate
policy: expert  # the privileged rule-based expert; ignored when checkpoint is set
checkpoint: null  # a Lightning checkpoint (weights only are read)
export: null  # or an mtlfd-export artifact folder (ONNX on onnxruntime, TorchScript on torch.jit)
intervention: none  # none | gt | shuffle | zero: what feeds a checkpoint's control path (mtlfd.eval.intervention)
camera_from_checkpoint: true  # drive with the camera the checkpoint / export was trained on (size, FOV)
expert: null  # EXPERTS config for policy=expert; null = the sim config's expert
workers: 2  # parallel episode processes (this machine has 2 cores)
device: cpu
precision: "32"  # or bf16 (autocast)
video: false  # write an overlay clip per video episode into <run folder>/videos/
video_episodes: 1  # the first N episodes of the suite
video_format: .gif  # or .mp4
progress: true
out_dir: ${paths.output_dir}
