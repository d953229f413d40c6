# Cosine decay over the whole run to 1 % of the start lr (counted in optimizer steps).
_target_: torch.optim.lr_scheduler.CosineAnnealingLR
T_max: ${trainer.max_steps}
eta_min: 3.0e-6
