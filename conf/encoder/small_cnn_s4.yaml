# small_cnn with a 5x5 stride-4 stem and a stride-1 last layer: the same stride-32 map (3x4 at 128x72)
# for ~34 MFLOPs/sample forward at 6x128x72 instead of 75.
type: small_cnn_s4
channels: [32, 64, 96, 128, 192]
in_channels: null  # derived: 3 * model.history
