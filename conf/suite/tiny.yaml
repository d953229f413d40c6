# @package _global_
# The tiny suite: short episodes in the tiny town, for tests and the quickstart (docs/benchmark.md).
#   mtlfd-evaluate suite=tiny [checkpoint=PATH]
# 3 cells x 2 towns x 3 seeds x 1 episode = 18 episodes (the expert: ~3 min on this busy 2-core machine).
defaults:
  - override /sim: tiny

suite:
  type: tiny
  seeds: [0, 1, 2]  # the confidence interval is taken over these
  episodes: 1  # per (town, cell, seed)
  cells:  # (CoRL2017 task, NoCrash traffic)
    - [straight, empty]
    - [one_turn, empty]
    - [navigation_dynamic, regular]
  sim_overrides:
    max_time_s: 1000.0  # the task's CoRL2017 time limit (route at 10 km/h) governs, not the env's
  towns:
    train: {}
    heldout: {town: {seed: 1, nx: 2, ny: 3}}  # the tiny grid has one layout per shape: transpose it
  traffic:
    empty: {n_vehicles: 0, n_pedestrians: 0}
    regular: {}  # the tiny town's own counts
    dense: {n_vehicles: 16, n_pedestrians: 30}
