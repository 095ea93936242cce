# @package _global_
# Reduced CPU preset: a useful model in <= 15 minutes on a 2-core CPU (same as the default trainer=cpu).
task_name: cpu
data:
  batch_size: 256
trainer:
  max_steps: 3000
  val_check_interval: 500
