# The paper's "no auxiliary guidance" baseline: alpha = beta = presence = 0 (control loss + L2 only).
type: none
gamma: 1.0e-5
speed: 0.0  # CILRS speed prediction (not an auxiliary *guidance* task: it never feeds the controls)
l2: all
control: mse
