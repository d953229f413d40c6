# torchvision MobileNetV3-Small trunk, out_dim 576; 34 MFLOPs/sample forward at 6x128x72 (small_cnn: 75).
# Random init (no weights are downloaded); the stem is widened to the stacked frames.
type: mobilenet_v3_small
in_channels: null  # derived: 3 * model.history; set it only to assert a value
