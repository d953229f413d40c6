# AdamW: decoupled weight decay instead of (or with) the loss's L2 term (set aux.gamma=0 to drop eq. 3's).
_target_: torch.optim.AdamW
lr: 3.0e-4
betas: [0.9, 0.999]
weight_decay: 0.01
