# Example plugin (plugins/gated_fusion): per-feature sigmoid gates instead of slot attention.
type: gated
embed_dim: 64
