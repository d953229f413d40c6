# torchvision RegNetY-400MF trunk, out_dim 440; 188 MFLOPs/sample forward at 6x128x72 (small_cnn: 75).
# Random init (no weights are downloaded); the stem is widened to the stacked frames.
type: regnet_y_400mf
in_channels: null  # derived: 3 * model.history; set it only to assert a value
