# Adam, the paper's optimizer (lr 3e-4). Any torch.optim class works: its _target_ and keyword
# arguments (the parameters are passed by the LightningModule).
#   python train.py optimizer=adamw optimizer.lr=1e-3
_target_: torch.optim.Adam
lr: 3.0e-4
betas: [0.9, 0.999]
weight_decay: 0.0  # the L2 term is in the loss (aux.gamma), as in eq. 3
# one fused kernel for all parameters instead of ~10 ops per tensor: on the CPU recipe's 58
# tensors (1.2 M weights) the step takes 1.6 ms instead of 3.5 (1 thread); the update equals the
# per-tensor one up to fp32 rounding (max 7e-9 after 5 steps). Works on CPU and CUDA.
fused: true
