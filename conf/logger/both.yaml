# CSV and wandb together.
defaults:
  - csv
  - wandb
