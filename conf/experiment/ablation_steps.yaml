# @package _global_
# Diffusion steps K: python train.py -m experiment=ablation_steps
# Trains only; the whole study (zero point, evaluations, tables, figures): experiments/plans/study.py (docs/study.md)
task_name: ablation_steps
hydra:
  sweeper:
    params:
      seed: 0,1,2                # >= 3 seeds: the study's error bars are the spread over them
      model.config.num_train_timesteps: 5,10,20,50
