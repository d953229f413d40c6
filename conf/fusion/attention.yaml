# Paper sec. 3.3: speed + command attend over the image feature, then affordances + primitives attend
# over the observation feature (Bahdanau soft attention over `slots` equal slices of the feature).
type: attention
slots: 16  # model.feature_dim must be divisible by it
hidden: 128
embed_dim: 64
