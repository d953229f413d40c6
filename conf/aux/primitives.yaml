# Primitive supervision only (alpha = presence = 0).
type: primitives
beta: 0.2
gamma: 1.0e-5
speed: 0.0
l2: all
control: mse
