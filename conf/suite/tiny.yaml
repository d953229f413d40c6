# @package _global_
# The tiny suite: short episodes in the tiny town, for tests and the quickstart (docs/benchmark.md).
#   mtlfd-evaluate suite=tiny [checkpoint=PATH]
# 3 cells x 2 towns x 3 seeds x 1 episode = 18 episodes, 3 per cell (the expert: ~3 min on this busy
# 2-core machine). 3 episodes per cell detect only a success difference of 0.9 or more (at a rate of
# 1): a smoke test of the pipeline, not a comparison of policies.
defaults:
  - override /sim: tiny

suite:
  type: tiny
  seeds: [0, 1, 2]  # the confidence interval is taken over these
  episodes: 1  # per (town, cell, seed)
  cells:  # (CoRL2017 task, NoCrash traffic; tiers per km of road: mtlfd.eval.suites.TRAFFIC_TIERS)
    - [straight, empty]
    - [one_turn, empty]
    - [navigation_dynamic, regular]  # 0.40 km of road: 3 vehicles, 7 pedestrians
  sim_overrides:
    max_time_s: 3600.0  # the task's NoCrash time limit (route at 5 km/h + 20 s) governs, not the env's
  towns:
    train: {}
    heldout: {town: {seed: 1, nx: 2, ny: 3}}  # the tiny grid has one layout per shape: transpose it
