# The focus camera's two views (sim.sensors.rgb.type=focus_camera: wide left, focus right), each through
# the same inner encoder, the pooled features concatenated (out_dim 2 x the inner's). Swap the inner one
# with e.g. encoder.encoder.type=small_cnn.
type: split_views
encoder: {type: small_cnn_s4}
views: 2
in_channels: null  # derived: 3 * model.history
