# @package _global_
# Overfit a few batches: the loss must go to ~0 if the model and labels are wired right.
trainer:
  overfit_batches: 4
  max_steps: 500
  val_check_interval: null
  check_val_every_n_epoch: 50
