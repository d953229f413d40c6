# Speed + command, then affordances + primitives, attend over the encoder's spatial grid (ResNet layer4 /
# small_cnn's last map, 1x1-conv projected to `dim`); each context joins the pooled feature.
# Attention maps are (B, h, w) over that grid (h, w = camera / 32), drawn over the camera in overlays.
type: spatial_attention
dim: 128  # channels of the projected grid = width of each attended context
hidden: 128
embed_dim: 64
