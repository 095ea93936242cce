# @package _global_
# History length L of the regime encoder: python train.py -m experiment=ablation_history
task_name: ablation_history
hydra:
  sweeper:
    params:
      window.history: 2,5,10,20
