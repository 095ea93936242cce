# Multi-GPU DDP: python train.py trainer=ddp trainer.devices=4; multi-node (per-node rank and master address, or
# SLURM): README "Train and sweep". One machine without GPUs: trainer=ddp_cpu.
defaults:
  - cpu
accelerator: auto
devices: auto
num_nodes: 1
strategy: ddp
sync_batchnorm: false
