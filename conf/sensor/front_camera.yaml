# Front camera at driver height (the paper's 320x180 image, 100 deg horizontal FOV).
# Built by mtlfd.sim.sensors.FrontCamera; ~1-2 ms/frame on one CPU thread (benchmarks/render_speed.py).
type: front_camera
width: 320          # px
height: 180         # px
fov_deg: 100.0      # horizontal field of view, degrees, in (0, 180)
mount_height: 1.3   # m above the ground
mount_forward: 0.5  # m ahead of the ego centre
pitch_deg: 8.0      # downward tilt, degrees; 8 puts the horizon ~40 % from the top
max_range: 60.0     # m; farther objects are not drawn and the ground fades into haze
