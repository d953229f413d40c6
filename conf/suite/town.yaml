# @package _global_
# The full benchmark (docs/benchmark.md): CoRL2017 task tiers x NoCrash traffic tiers, in the training
# town and a held-out layout.
#   mtlfd-evaluate suite=town workers=2 [checkpoint=PATH]
# 5 cells x 2 towns x 3 seeds x 2 episodes = 60 episodes.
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
    max_time_s: 1000.0
  towns:
    train: {}  # the layout the demonstrations come from (town seed 0)
    heldout: {town: {seed: 1}}  # same size, other missing edges / T junctions / signal offsets
  traffic:
    empty: {n_vehicles: 0, n_pedestrians: 0}
    regular: {n_vehicles: 120, n_pedestrians: 140}  # the paper's counts
    dense: {n_vehicles: 200, n_pedestrians: 250}  # ~ the town's spawn capacity (216)
