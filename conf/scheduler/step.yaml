# The paper's "learning rate decay": the lr halves every step_size optimizer steps.
# Any torch.optim.lr_scheduler class works (_target_ + keyword arguments); it steps every optimizer step.
_target_: torch.optim.lr_scheduler.StepLR
step_size: 10000
gamma: 0.5
