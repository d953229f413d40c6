# @package _global_
# NoCrash only: navigation routes in empty, regular and dense traffic, training + held-out town.
#   mtlfd-evaluate suite=nocrash workers=2
# 3 cells x 2 towns x 3 seeds x 3 episodes = 54 episodes, 9 per cell: a cell detects a success
# difference of 0.55 (at a rate of 1) or none (at 0.5).
defaults:
  - override /sim: default

suite:
  type: nocrash
  seeds: [0, 1, 2]
  episodes: 3
  cells:  # tiers per km of road (mtlfd.eval.suites.TRAFFIC_TIERS: NoCrash's Town01 densities)
    - [navigation, empty]
    - [navigation_dynamic, regular]
    - [navigation_dynamic, dense]
  sim_overrides:
    max_time_s: 3600.0  # the task's NoCrash time limit (route at 5 km/h + 20 s) governs, not the env's
  towns:
    train: {}
    heldout: {town: {seed: 1}}
