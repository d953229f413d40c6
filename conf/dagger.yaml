# DAgger with the privileged expert (docs/dagger.md): behaviour cloning on the demonstrations
# (iteration 0), then iterations of policy rollouts labelled by the expert, aggregated and trained on.
#   mtlfd-dagger                                       # tiny town, small CNN, 128x72 camera
#   mtlfd-dagger dagger=drive_cpu                      # the CPU recipe (<= 60 min on 2 cores)
#   mtlfd-dagger 'dagger.beta=[1,0.5,0.25,0,0]' dagger.mode=retrain dagger.workers=4
#   mtlfd-dagger hydra.run.dir=<its folder>            # a killed run continues where it stopped
# Every train.py setting applies (encoder=, fusion=, aux=, data.sampling=, trainer.*, ...); the
# suite (suite=tiny|town) is what each iteration is scored on, closed loop.
defaults:
  - train
  - suite: tiny
  - _self_  # the generic settings below, then the recipe's
  - dagger: tiny  # the recipe, conf/dagger/<name>.yaml: tiny (quickstart) | drive_cpu

task_name: dagger

dagger:
  # beta_k = probability that a step executes the expert's action in iteration k's rollouts; beta[0]
  # must be 1 (iteration 0 = the DART demonstrations), so the run has len(beta) iterations
  # (3 DAgger iterations: with 2, one training seed of three still left the road in 13 of 18 episodes).
  # beta: lbc = Learning by Cheating's schedule, 1 then 0.5 * 0.95^k, for dagger.iterations iterations
  beta: [1.0, 0.5, 0.0, 0.0]
  iterations: null  # with beta: lbc, the run's iterations (iteration 0 included); null with a list
  steps: [1200, 600, 600, 600]  # optimizer steps per iteration (one value = the same for all)
  episodes: 12  # rollouts recorded per iteration k >= 1
  max_frames: ${data.generate.max_frames}
  seed_base: 1000000  # rollout seeds: seed_base + 10000 k + j (apart from demonstration seeds)
  mode: finetune  # finetune: from iteration k-1's weights | retrain: from scratch on the aggregate
  drive: last  # the checkpoint of an iteration that drives the next rollouts and is scored: last | best
  workers: 2  # parallel rollout / evaluation processes
  evaluate: true  # score every iteration closed-loop on the suite (false: only the last)
  # the expert takes over for takeover_s when the policy drifts out of its lane, stalls where the
  # expert would drive, or (brake_gap set) brakes brake_gap less than the expert for brake_s while
  # moving. brake_gap stays null: 0.5 trained worse policies (experiments/brake_gap).
  # safety=null: the policy drives until a collision / off-road ends the episode
  safety: {max_lateral_m: 1.0, stall_s: 2.0, stall_speed_ms: 0.5, go_throttle: 0.2, takeover_s: 3.0,
           brake_gap: null, brake_s: 0.5}
  start: null  # a trained checkpoint to use as iteration 0's policy instead of training one
  # which iteration ships as RUN/policy.ckpt (mtlfd.dagger.select): null = the last one, or
  # {first: K, suites: {name: [mtlfd-evaluate overrides], ...}}: iterations K.. are scored closed-loop on
  # those suites (seeds the final evaluation does not use) and the one with the most successes ships
  select: null
  # LBC-style options (docs/dagger.md, "LBC-style options"), all off (null):
  # seconds before a collision whose frames a collision rollout leaves out of the aggregate (LBC: 0.5)
  drop_before_collision_s: null
  # w: a frame is drawn for training with weight 1 + w * d, d = the largest |policy - expert| over the
  # controls of disagreement_on (capped at 1); LBC weighs every output: [steer, throttle, brake]
  disagreement_weight: null
  disagreement_on: [brake]
  # share of each iteration's rollouts driven in the traffic of the suite's traffic cells
  traffic_share: null
