# torchvision EfficientNet-B0 trunk, out_dim 1280; 183 MFLOPs/sample forward at 6x128x72 (small_cnn: 75).
# Random init (no weights are downloaded); the stem is widened to the stacked frames.
type: efficientnet_b0
in_channels: null  # derived: 3 * model.history; set it only to assert a value
