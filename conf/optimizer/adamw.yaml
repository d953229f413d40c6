# AdamW: decoupled weight decay instead of (or with) the loss's L2 term (set aux.gamma=0 to drop eq. 3's).
_target_: torch.optim.AdamW
lr: 3.0e-4
betas: [0.9, 0.999]
weight_decay: 0.01
# one fused kernel for all parameters instead of ~10 ops per tensor: on the CPU recipe's 58
# tensors (1.2 M weights) the step takes 1.6 ms instead of 3.5 (1 thread); the update equals the
# per-tensor one up to fp32 rounding (max 7e-9 after 5 steps). Works on CPU and CUDA.
fused: true
