# @package _global_
# Diffusion steps K: python train.py -m experiment=ablation_steps
task_name: ablation_steps
hydra:
  sweeper:
    params:
      model.config.num_train_timesteps: 5,10,20,50
