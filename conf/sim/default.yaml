# The default town: ~3.3 km of two-way road, 120 NPC vehicles and 140 pedestrians (the paper's counts).
#   mtlfd-generate sim=default            # or override e.g. sim.n_vehicles=60 sim.town.seed=7
# Every key is checked by mtlfd.sim.config.SimConfig.from_mapping before anything runs.
town:
  type: grid
  seed: 0              # layout seed: a held-out town is one seed away
  nx: 5                # junctions per row
  ny: 4                # junctions per column
  block_length: 140.0  # m between junction centres; 120 NPCs jam in much smaller towns
  lanes: 1             # per direction
  lane_width: 3.5      # m
  remove_fraction: 0.12  # share of grid edges removed -> T junctions and bends
  speed_limit: 12.0    # m/s on roads (43 km/h)
  turn_speed_limit: 6.0  # m/s on turning connectors
  corner_radius: 8.0   # m kerb radius; tighter corners exceed the 35 deg steering lock
  sidewalk_width: 3.0  # m
n_vehicles: 120
n_pedestrians: 140
sim_hz: 12.0           # physics sub-steps per second
record_hz: 6.0         # recorded frames and expert decisions per second (paper: 6)
max_time_s: 480.0      # truncation: a 1.3 km route (the longest) at CoRL2017's 10 km/h rule (eval.suites)
stuck_s: 90.0          # standing still this long ends the episode ("no passage"; signal queues take ~40 s)
n_goals: 1             # random goal lanes the route visits (one goal: routes of ~0.3-1 km)
command_distance_m: 20.0  # turn commands start this far before a junction
render: true           # false: skip cameras (black rgb) for fast statistics
lights:                # two-phase signals at 4-way crossings (mtlfd.sim.signals)
  left_s: 3.0          # protected turns open each phase (permissive lefts starve behind oncoming traffic)
  green_s: 15.0        # maximum green when actuated
  yellow_s: 3.0
  all_red_s: 2.0        # a left turner still waiting may clear the junction now
  actuated: true       # skip unused turn intervals, rest in green, gap out when the approaches empty
  min_green_s: 3.0
  demand_m: 30.0       # a vehicle this close to a stop line calls for green
traffic:
  a_max: 3.0           # m/s^2; at 2.0 a car starting at the line holds the junction box ~5 s
  b_comf: 3.0          # m/s^2
  b_hard: 8.0          # m/s^2
  headway_s: 1.0      # s, urban car following
  min_gap_m: 2.0
  speed_factor: [0.9, 1.0]     # desired speed / limit, per NPC
  sudden_stop_rate: [0.002, 0.01]  # 1/s, each NPC draws its own rate: brake to a halt ("temporal noise", paper 4.1)
  sudden_stop_s: [2.0, 8.0]    # s, each NPC draws how long it then stands
  broken_down: [1, 3]          # vehicles per episode standing mid-block from the start (<= 1 per 30 NPCs; the first on the ego's route)
  broken_down_s: [30.0, 60.0]  # s they stand before driving on
  deadlock_s: 8.0              # a waiting head then ignores right of way (never conflicts)
  claim_s: null                # s: a head waiting this long claims its movement (conflicting ones wait); sim=two_lane sets it
  # MOBIL lane changes of NPCs on multi-lane roads (town.lanes >= 2; Kesting et al. 2007)
  politeness: 0.3              # weight of the new follower's loss
  lane_change_gain: 0.3        # m/s^2 a change must gain
  lane_change_safe_brake: 3.0  # m/s^2 the new or old follower may have to brake at most
  lane_change_s: 3.0           # s to move across to the new lane's centre
pedestrians:
  speed: [0.8, 1.8]            # m/s max walking speed, uniform per person
  crossing_cost: [2.0, 8.0]    # route cost multiplier of road crossings (higher = fewer jaywalkers)
  max_angle_deg: 40.0          # crossing angle from perpendicular, uniform in [-max, max]
  gap_m: 15.0                  # wait at the kerb while a moving vehicle is this close
noise:                         # DART-style noise on the executed controls (paper 4.2)
  enabled: true
  onset_rate: [0.05, 0.15]     # events per second, the episode's rate drawn uniformly
  duration_s: [0.5, 2.0]
  steer_magnitude: [0.1, 0.35]
  pedal_magnitude: [0.2, 0.5]
  steer_share: 0.5
expert:
  type: rule_based
  version: 8           # mtlfd.sim.expert.EXPERT_VERSION: recorded on the dataset card
  overtake: true
# Each sensor is a SENSORS entry by `type` with its constructor's keyword arguments (mtlfd.sim.sensors;
# a plugin sensor is one more entry: docs/plugins.md). The keys not set here keep the class defaults.
sensors:
  rgb:  # the front camera at driver height: the paper's 320x180 image, 100 deg horizontal FOV
    type: front_camera  # ~1-2 ms/frame on one CPU thread (benchmarks/render_speed.py)
    width: 320    # px
    height: 180   # px
    fov_deg: 100.0  # horizontal field of view, degrees, in (0, 180)
    # mount_height 1.3 m, mount_forward 0.5 m, pitch_deg 8 (horizon ~40 % from the top),
    # max_range 60 m (farther objects are not drawn; the ground fades into haze)
    # type: focus_camera (with width: 256) puts a 51-deg focus view beside a 128-px wide view
    # (docs/training.md, "The focus view"; train it with encoder=split_views)
  bev:  # heading-aligned bird's-eye view: ego heading up, ego drawn in cyan; < 1 ms/frame
    type: bev
    size: 128     # px, square
    metres: 40.0  # m of world across the image (0.31 m/px); the view centre lies 0.3 x 40 m ahead
