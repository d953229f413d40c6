# The default town with two lanes per direction: NPCs change lanes by MOBIL, the expert changes lanes
# to reach the lane its turn leaves from (left turns from the inner lane, right turns from the outer).
#   python experiments/sim_stats/sim_stats.py --sim two_lane --episodes 100   # its behaviour (experiments/sim_stats)
#   mtlfd-generate sim=two_lane
defaults:
  - default
  - _self_

town:
  lanes: 2
traffic:
  # two lanes of oncoming traffic leave a waiting left turner no gap: after 12 s it claims its turn
  claim_s: 12.0
