# ResNet-18 (out_dim 512). weights_path: a local torchvision state_dict (.pth); the RGB stem is inflated
# across the stacked frames. Nothing is ever downloaded.
type: resnet18
weights_path: null
in_channels: null  # derived: 3 * model.history; set it only to assert a value
