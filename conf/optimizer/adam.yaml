# Adam, the paper's optimizer (lr 3e-4). Any torch.optim class works: its _target_ and keyword
# arguments (the parameters are passed by the LightningModule).
#   python train.py optimizer=adamw optimizer.lr=1e-3
_target_: torch.optim.Adam
lr: 3.0e-4
betas: [0.9, 0.999]
weight_decay: 0.0  # the L2 term is in the loss (aux.gamma), as in eq. 3
