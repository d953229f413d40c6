# @package _global_
# The town suite sized for power (docs/benchmark.md): the five cells in the training town and two
# held-out layouts, on evaluation seeds no setting was tuned on.
#   mtlfd-evaluate suite=town_full workers=2 [checkpoint=PATH]
# 5 cells x 3 towns x 5 seeds x 34 episodes = 2,550 episodes, 170 per cell: enough that a success
# difference of 0.15 in one cell is detectable at any rate (two-sided two-proportion test at 5%, 80%
# power: 0.15 at a rate of 0.5, 0.11 at 0.9; mtlfd.eval.metrics.min_detectable_difference).
defaults:
  - override /sim: default

suite:
  type: town_full
  # never used for development or tuning (100-104 held expert 7's run and 110-114 expert 8's first;
  # their failures were traced, and the fixes are in expert 8)
  seeds: [120, 121, 122, 123, 124]
  episodes: 34  # per (town, cell, seed)
  cells:
    - [straight, empty]
    - [one_turn, empty]
    - [navigation, empty]
    - [navigation_dynamic, regular]
    - [navigation_dynamic, dense]
  sim_overrides:
    max_time_s: 3600.0  # the task's NoCrash time limit (route at 5 km/h + 20 s) governs, not the env's
  towns:
    train: {}
    heldout: {town: {seed: 1}}
    heldout2: {town: {seed: 2}}
