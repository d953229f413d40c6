# The no-attention baseline matched in width to `attention`: each concatenation is followed by
# Linear + ReLU to attention's widths (obs 2 * feature_dim, control 4 * feature_dim), so the heads are
# the same size. Parameter counts of every variant: docs/training.md.
type: concat_wide
embed_dim: 64
