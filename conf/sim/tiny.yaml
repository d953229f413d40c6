# A 3x2 town with a handful of agents, for tests and the quickstart.
#   mtlfd-generate data=tiny sim=tiny episodes=20
defaults:
  - default
  - _self_

town:
  nx: 3
  ny: 2
  block_length: 80.0
n_vehicles: 8
n_pedestrians: 10
max_time_s: 90.0
n_goals: 1
