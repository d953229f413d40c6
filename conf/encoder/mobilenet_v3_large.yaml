# torchvision MobileNetV3-Large trunk, out_dim 960; 100 MFLOPs/sample forward at 6x128x72 (small_cnn: 75).
# Random init (no weights are downloaded); the stem is widened to the stacked frames.
type: mobilenet_v3_large
in_channels: null  # derived: 3 * model.history; set it only to assert a value
