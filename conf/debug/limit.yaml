# @package _global_
trainer:
  max_steps: 20
  val_check_interval: 10
  limit_val_batches: 2
