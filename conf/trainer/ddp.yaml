# Multi-GPU / multi-node: python train.py trainer=ddp trainer.devices=4 trainer.num_nodes=2
defaults:
  - cpu
accelerator: auto
devices: auto
num_nodes: 1
strategy: ddp
sync_batchnorm: false
