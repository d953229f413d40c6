# @package _global_
# mtlfd-dagger's default recipe: the tiny town, the small CNN on a 128x72 camera (what make quickstart runs).
#   mtlfd-dagger dagger=tiny        # (the default)
defaults:
  - override /data: tiny
  - override /encoder: small_cnn
sim:
  sensors:
    rgb: {width: 128, height: 72}  # the small CNN trains ~6x faster than on 320x180 frames
data:
  path: ${paths.data_dir}/demos_tiny_128x72
  val_fraction: 0.1
trainer:
  val_check_interval: 200
  enable_progress_bar: true

dagger:
  # beta_k = probability that a step executes the expert's action in iteration k's rollouts; beta[0]
  # must be 1 (iteration 0 = the DART demonstrations), so the run has len(beta) iterations
  beta: [1.0, 0.5, 0.0]
  steps: [1200, 600, 600]  # optimizer steps per iteration (one value = the same for all)
  episodes: 12  # rollouts recorded per iteration k >= 1
  max_frames: ${data.generate.max_frames}
  seed_base: 1000000  # rollout seeds: seed_base + 10000 k + j (apart from demonstration seeds)
  mode: finetune  # finetune: from iteration k-1's weights | retrain: from scratch on the aggregate
  drive: last  # the checkpoint of an iteration that drives the next rollouts and is scored: last | best
  workers: 2  # parallel rollout / evaluation processes
  evaluate: true  # score every iteration closed-loop on the suite (false: only the last)
  # the expert takes over for takeover_s when the policy drifts out of its lane or stalls where the
  # expert would drive (null: the policy drives until a collision / off-road ends the episode)
  safety: {max_lateral_m: 1.0, stall_s: 2.0, stall_speed_ms: 0.5, go_throttle: 0.2, takeover_s: 3.0}
  start: null  # a trained checkpoint to use as iteration 0's policy instead of training one
