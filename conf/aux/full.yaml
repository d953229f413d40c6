# MT-LfD (paper eq. 3, sec. 5): L = MSE(u) + alpha MSE(affordances) + beta BCE(primitives) + gamma L2
# + presence BCE(presence, affordance_mask) + speed MSE(speed) (docs/training.md).
type: full
alpha: 0.1
beta: 0.2
gamma: 1.0e-5
presence: 0.1  # BCE of the presence heads against affordance_mask (used when model.heads.presence is set)
speed: 0.0     # CILRS speed prediction from the image feature; > 0 (e.g. aux.speed=0.05) builds the head
l2: all        # all: every parameter (eq. 3 as written) | weights: no biases / normalisation parameters
control: mse   # mse: eq. 3 | bce_pedals: cross-entropy on throttle / brake (their sigmoid's gradient)
