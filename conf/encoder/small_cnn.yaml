# Five stride-2 conv layers for CPU work (tests, quickstart, the ablation grid on a laptop).
type: small_cnn
channels: [32, 64, 96, 128, 192]
in_channels: null  # derived: 3 * model.history
