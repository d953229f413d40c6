# Affordance (and presence) supervision only (beta = 0).
type: affordances
alpha: 0.1
gamma: 1.0e-5
presence: 0.1
speed: 0.0
l2: all
control: mse
