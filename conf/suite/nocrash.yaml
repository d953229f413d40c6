# @package _global_
# NoCrash only: navigation routes in empty, regular and dense traffic, training + held-out town.
#   mtlfd-evaluate suite=nocrash workers=2
defaults:
  - override /sim: default

suite:
  type: nocrash
  seeds: [0, 1, 2]
  episodes: 3
  cells:
    - [navigation, empty]
    - [navigation_dynamic, regular]
    - [navigation_dynamic, dense]
  sim_overrides:
    max_time_s: 1000.0
  towns:
    train: {}
    heldout: {town: {seed: 1}}
  traffic:
    empty: {n_vehicles: 0, n_pedestrians: 0}
    regular: {n_vehicles: 120, n_pedestrians: 140}
    dense: {n_vehicles: 200, n_pedestrians: 250}
