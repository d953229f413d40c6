# The paper's "baseline with no attention": plain concatenation at both fusion points.
type: concat
embed_dim: 64
