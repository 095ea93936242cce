# W&B offline + CSV always.
defaults:
  - wandb
  - csv
