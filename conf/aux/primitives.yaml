# Primitive supervision only (alpha = 0).
type: primitives
beta: 0.2
gamma: 1.0e-5
