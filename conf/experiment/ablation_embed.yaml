# @package _global_
# Regime descriptor size: python train.py -m experiment=ablation_embed
task_name: ablation_embed
hydra:
  sweeper:
    params:
      model.config.embed_dim: 8,16,32,64
