# The paper's "no auxiliary guidance" baseline: alpha = beta = 0 (control loss + L2 only).
type: none
gamma: 1.0e-5
