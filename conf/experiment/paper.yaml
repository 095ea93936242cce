# @package _global_
# The paper's budget (Implementation): Adam 2e-4, batch 256, 50k steps, K = 20 (its wall time on a CPU:
# experiments/results/paper_budget.md); on a GPU add trainer=gpu.
task_name: paper
data:
  batch_size: 256
trainer:
  max_steps: 50000
  val_check_interval: 2500
