# @package _global_
# Regime descriptor size: python train.py -m experiment=ablation_embed
# Trains only; the whole study (zero point, evaluations, tables, figures): experiments/plans/study.py (docs/study.md)
task_name: ablation_embed
hydra:
  sweeper:
    params:
      seed: 0,1,2                # >= 3 seeds: the study's error bars are the spread over them
      model.config.embed_dim: 8,16,32,64
