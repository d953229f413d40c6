# The paper's encoder. weights_path: a local torchvision state_dict (.pth); the RGB stem is inflated
# across the stacked frames. Nothing is ever downloaded.
type: resnet50
weights_path: null
in_channels: null  # derived: 3 * model.history; set it only to assert a value
