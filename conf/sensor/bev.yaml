# Heading-aligned bird's-eye view: ego heading up, ego drawn in cyan.
# Built by mtlfd.sim.sensors.BirdsEyeView; one affine warp + rectangles, < 1 ms/frame.
type: bev
size: 128      # px, square
metres: 40.0   # m of world across the image (0.31 m/px)
ahead: 0.3     # view centre lies 0.3 * metres = 12 m ahead of the ego (more road ahead than behind)
