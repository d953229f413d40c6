# MT-LfD (paper eq. 3, sec. 5): L = MSE(u) + alpha MSE(affordances) + beta BCE(primitives) + gamma L2
type: full
alpha: 0.1
beta: 0.2
gamma: 1.0e-5
