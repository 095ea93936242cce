# @package _global_
# One training and one validation batch through the whole pipeline: python train.py debug=fdr
defaults:
  - override /logger: none
trainer:
  fast_dev_run: true
