# One machine, two CPU processes over gloo (what a laptop or CI can run): python train.py trainer=ddp_cpu
# Each process trains on its share of every batch's windows; Lightning starts the second process itself.
defaults:
  - cpu
accelerator: cpu
devices: 2
num_nodes: 1
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  process_group_backend: gloo
