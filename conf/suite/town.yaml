# @package _global_
# The full benchmark (docs/benchmark.md): CoRL2017 task tiers x NoCrash traffic tiers, in the training
# town and a held-out layout.
#   mtlfd-evaluate suite=town workers=2 [checkpoint=PATH]
# 5 cells x 2 towns x 3 seeds x 2 episodes = 60 episodes, 6 per cell: a cell detects a success
# difference of 0.7 (at a rate of 1) or none (at 0.5); suite=town_full is sized to detect 0.15.
defaults:
  - override /sim: default

suite:
  type: town
  seeds: [0, 1, 2]
  episodes: 2
  cells:
    - [straight, empty]  # CoRL2017 "straight"
    - [one_turn, empty]  # CoRL2017 "one turn"
    - [navigation, empty]  # CoRL2017 "navigation" = NoCrash "empty"
    - [navigation_dynamic, regular]  # CoRL2017 "navigation with dynamic obstacles" = NoCrash "regular"
    - [navigation_dynamic, dense]  # NoCrash "dense"
  sim_overrides:
    max_time_s: 3600.0  # the task's NoCrash time limit (route at 5 km/h + 20 s) governs, not the env's
  towns:
    train: {}  # the layout the demonstrations come from (town seed 0)
    heldout: {town: {seed: 1}}  # same size, other missing edges / T junctions / signal offsets
  # traffic tiers per km of road (mtlfd.eval.suites.TRAFFIC_TIERS): on the default town's 3.16 km,
  # regular = 22 vehicles + 54 pedestrians, dense = 109 + 272; `paper` = the paper's 120 + 140
  # (the demonstrations' density, where results before benchmark v2 were measured)
