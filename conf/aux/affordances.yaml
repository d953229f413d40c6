# Affordance supervision only (beta = 0).
type: affordances
alpha: 0.1
gamma: 1.0e-5
