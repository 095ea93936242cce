# @package _global_
# History length L of the regime encoder: python train.py -m experiment=ablation_history
# Trains only; the whole study (zero point, evaluations, tables, figures): experiments/plans/study.py (docs/study.md)
task_name: ablation_history
hydra:
  sweeper:
    params:
      seed: 0,1,2                # >= 3 seeds: the study's error bars are the spread over them
      window.history: 1,5,10,20
